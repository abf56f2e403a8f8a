"""Grades out of the grader: a CSV for the LMS, and Gradescope's results.json.

Both read a grading report: the document `python -m autograder grade --json` writes,

    {"assignment": "ps1_mdp_review",
     "students": {"alice": {"score": 7.0, "max_score": 10.0,
                            "parts": {"q1": {"score": 3.0, "max_score": 3.0,
                                             "status": "passed", "message": ""}, ...}},
                  "bob": {"score": 0.0, "max_score": 10.0, "parts": {...},
                          "error": "the notebook is not valid JSON"}}}

where a student entry with an "error" key is a submission the grader could not grade at
all (see reports.py). A score of 0 is a real score; an empty score is none.

CSV, one row per student: student_id, assignment, score, max_score, status, then one
column per part (named by its grade_id) holding the part's score. `status` is

* "graded": the grader ran the submission; score is what it earned, 0 included;
* "grading failed": the submission could not be graded (the entry's "error"); score
  and parts are empty, so nobody mistakes the failure for a zero;
* "not submitted": on the roster, with no submission; score and parts are empty.

Students who submitted but are not on the roster are listed too (as "graded"), so that
an id that does not match the roster shows up instead of vanishing.

Gradescope runs its autograder once per submission and reads one results.json
(https://gradescope-autograders.readthedocs.io/en/latest/specs/), so `write_gradescope`
writes one student's: {"score", "output", "tests": [{"name", "score", "max_score",
"status": "passed"|"failed", "output"}]}. Only "passed" is passed; every other status is
failed, with the part's message (what behaviour differed, never test code) as output.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import tempfile
from pathlib import Path

from .reports import ReportError
from .results import STATUSES

GRADED = "graded"
NOT_SUBMITTED = "not submitted"
GRADING_FAILED = "grading failed"

FIXED_COLUMNS = ("student_id", "assignment", "score", "max_score", "status")

#: What a student reads on Gradescope for a part that did not pass and has no message.
STATUS_TEXT = {
    "passed": "",
    "failed": "A behaviour of your code differed from the expected one.",
    "error": "Your code raised an error or returned something unusable.",
    "timeout": "Your code ran past this part's time limit.",
    "memory": "Your code ran out of memory.",
    "missing": "The code this part needs is not in your notebook.",
}


# --- reading and checking a report ---------------------------------------------------


def load_report(path: Path) -> dict:
    """The report in the JSON file `path`, checked by `validate_report`; a ReportError
    that says what is wrong otherwise."""
    path = Path(path)
    try:
        report = json.loads(path.read_text(encoding="utf-8"))
    except OSError as error:
        raise ReportError(f"cannot read the report {path}: {error.strerror or error}") from None
    except ValueError as error:
        raise ReportError(f"{path} is not JSON ({error}); expected the file `grade --json` writes") from None
    validate_report(report, source=str(path))
    return report


def validate_report(report: object, *, source: str = "report") -> None:
    """Raise a ReportError naming the first thing in `report` that is not in the
    report's shape (see the module docstring), e.g. `students.bob.parts.q1.status`."""
    _expect(isinstance(report, dict), source, "the report", "an object with 'assignment' and 'students'")
    _expect(
        isinstance(report.get("assignment"), str) and report["assignment"],
        source,
        "assignment",
        "the assignment's name",
    )
    _expect(isinstance(report.get("students"), dict), source, "students", "an object: student id -> entry")
    for student_id, entry in report["students"].items():
        _validate_entry(entry, source, f"students.{student_id}")


def _validate_entry(entry: object, source: str, where: str) -> None:
    _expect(isinstance(entry, dict), source, where, "an object with score, max_score and parts")
    if "error" in entry:
        _expect(isinstance(entry["error"], str), source, f"{where}.error", "a message (a string)")
    for key in ("score", "max_score"):
        _expect(_is_number(entry.get(key)) and entry[key] >= 0, source, f"{where}.{key}", "a number >= 0")
    parts = entry.get("parts", {} if "error" in entry else None)
    _expect(isinstance(parts, dict), source, f"{where}.parts", "an object: grade_id -> part")
    for grade_id, part in parts.items():
        _validate_part(part, source, f"{where}.parts.{grade_id}")


def _validate_part(part: object, source: str, where: str) -> None:
    _expect(isinstance(part, dict), source, where, "an object with score, max_score, status and message")
    for key in ("score", "max_score"):
        _expect(_is_number(part.get(key)) and part[key] >= 0, source, f"{where}.{key}", "a number >= 0")
    _expect(part["score"] <= part["max_score"], source, f"{where}.score", "at most max_score")
    _expect(part.get("status") in STATUSES, source, f"{where}.status", f"one of {', '.join(STATUSES)}")
    _expect(isinstance(part.get("message", ""), str), source, f"{where}.message", "a string")


def _expect(ok: bool, source: str, where: str, expected: str) -> None:
    if not ok:
        raise ReportError(f"{source} is not a grading report: {where} should be {expected}")


def _is_number(value: object) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


# --- CSV ------------------------------------------------------------------------------


def write_csv(report: dict, path: Path, *, roster: list[str] | None = None) -> None:
    """Write the CSV described in the module docstring to `path` (replacing it whole,
    never leaving half a file). `roster`: every student who should have submitted."""
    validate_report(report)
    rows = csv_rows(report, roster=roster)
    columns = [*FIXED_COLUMNS, *part_ids(report)]
    text = io.StringIO()
    writer = csv.DictWriter(text, fieldnames=columns, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    _write_atomically(Path(path), text.getvalue())


def csv_rows(report: dict, *, roster: list[str] | None = None) -> list[dict[str, str]]:
    """The CSV's rows as dicts of strings, sorted by student id."""
    students = report["students"]
    max_score = _assignment_max_score(report)
    rows = []
    for student_id in sorted(set(students) | set(roster or ())):
        entry = students.get(student_id)
        row = {
            "student_id": student_id,
            "assignment": report["assignment"],
            "max_score": max_score,
            "score": "",
            "status": _status(entry),
        }
        if row["status"] == GRADED:
            row["score"] = _number(entry["score"])
            row["max_score"] = _number(entry["max_score"])
            row.update({grade_id: _number(part["score"]) for grade_id, part in entry["parts"].items()})
        rows.append(row)
    return rows


def part_ids(report: dict) -> list[str]:
    """Every part's grade_id, in the order the report first lists them."""
    ids: dict[str, None] = {}
    for entry in report["students"].values():
        ids.update(dict.fromkeys(entry.get("parts", {})))
    return list(ids)


def _status(entry: dict | None) -> str:
    if entry is None:
        return NOT_SUBMITTED
    return GRADING_FAILED if "error" in entry else GRADED


def _assignment_max_score(report: dict) -> str:
    """The assignment's points, from the graded students (they all have the same); ""
    when nobody was graded."""
    graded = [entry["max_score"] for entry in report["students"].values() if _status(entry) == GRADED]
    return _number(max(graded)) if graded else ""


def _number(value: float) -> str:
    """3.0 -> "3", 2.5 -> "2.5": what a gradebook import expects."""
    return f"{value:.15g}"


# --- Gradescope ------------------------------------------------------------------------


def write_gradescope(report: dict, path_or_dir: Path, *, student: str | None = None) -> Path:
    """Write `student`'s Gradescope results.json to `path_or_dir` (a file, or a folder to
    put results.json in); `student` may be left out when the report has only one.
    Returns the file written."""
    validate_report(report)
    results = gradescope_results(report, _one_student(report, student))
    target = Path(path_or_dir)
    if target.is_dir():
        target = target / "results.json"
    _write_atomically(target, json.dumps(results, indent=2) + "\n")
    return target


def gradescope_results(report: dict, student: str) -> dict:
    """One student's results in Gradescope's results.json shape."""
    entry = report["students"][student]
    if "error" in entry:
        return {"score": 0.0, "output": f"Your submission could not be graded: {entry['error']}", "tests": []}
    tests = [_gradescope_test(grade_id, part) for grade_id, part in entry["parts"].items()]
    total = f"{_number(entry['score'])} / {_number(entry['max_score'])}"
    return {"score": float(entry["score"]), "output": f"{report['assignment']}: {total}", "tests": tests}


def _gradescope_test(grade_id: str, part: dict) -> dict:
    return {
        "name": grade_id,
        "score": float(part["score"]),
        "max_score": float(part["max_score"]),
        "status": "passed" if part["status"] == "passed" else "failed",
        "output": part.get("message") or STATUS_TEXT[part["status"]],
    }


def _one_student(report: dict, student: str | None) -> str:
    students = report["students"]
    if student is None:
        if len(students) != 1:
            raise ReportError(f"the report has {len(students)} students; name the one whose results.json to write")
        return next(iter(students))
    if student not in students:
        known = ", ".join(sorted(students)) or "none"
        raise ReportError(f"student {student!r} is not in the report of {report['assignment']} (students: {known})")
    return student


def _write_atomically(path: Path, text: str) -> None:
    """Write to a temporary file next to `path`, then rename it over `path`: a reader
    (or an interrupt) sees the old file or the new one, never half of one."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, partial = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as out:
            out.write(text)
        os.replace(partial, path)
    except BaseException:
        os.unlink(partial)
        raise
