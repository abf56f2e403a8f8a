"""The grader's own record of every verdict: course/reports/<assignment>.json.

nbgrader's gradebook keeps scores; this keeps what exports need beyond them (each
part's status and message, and whether a submission could be graded at all). Each
grading run merges its students into the file, so grading one student again
replaces only that student. The file has the `--json` shape, plus an "error" key
for a student whose submission could not be graded.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from .results import StudentResult


class ReportError(Exception):
    """No report to export, or a report file that is not what the grader wrote."""


def report_path(course_dir: Path, assignment: str) -> Path:
    return course_dir / "reports" / f"{assignment}.json"


def student_entry(result: StudentResult) -> dict:
    entry = result.to_json()
    if result.failure:
        entry["error"] = result.failure
    return entry


def update(course_dir: Path, assignment: str, results: list[StudentResult]) -> None:
    """Merge `results` into the assignment's report, atomically (write, then rename)."""
    path = report_path(course_dir, assignment)
    report = read(path) if path.exists() else {"assignment": assignment, "students": {}}
    for result in results:
        report["students"][result.student_id] = student_entry(result)
    # Students by id; each entry's keys and parts as graded (the notebook's order, which
    # the exports' columns and tests follow), not sorted by name.
    report["students"] = dict(sorted(report["students"].items()))
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_suffix(".json.partial")
    partial.write_text(dumps(report))
    os.replace(partial, path)


def dumps(report: dict) -> str:
    """The report as JSON with one student per line.

    The file is written again after every student; one line per student keeps it to
    json's C encoder (autograder/DESIGN.md, "The report, one student per line").
    """
    students = ",\n".join(
        f"  {json.dumps(student_id)}: {json.dumps(entry)}" for student_id, entry in report["students"].items()
    )
    return f'{{"assignment": {json.dumps(report["assignment"])}, "students": {{\n{students}\n}}}}\n'


def read(path: Path) -> dict:
    try:
        report = json.loads(path.read_text())
    except (OSError, ValueError) as error:
        raise ReportError(f"{path} is not a readable grading report ({error}); grade the assignment again") from None
    if not isinstance(report, dict) or not isinstance(report.get("students"), dict) or "assignment" not in report:
        raise ReportError(f"{path} is not a grading report; grade the assignment again")
    return report


def load(course_dir: Path, assignment: str | None) -> dict:
    """The report of `assignment`, or of the only assignment graded so far."""
    folder = course_dir / "reports"
    if assignment is None:
        found = sorted(folder.glob("*.json")) if folder.is_dir() else []
        if len(found) != 1:
            names = ", ".join(p.stem for p in found) or "none yet"
            raise ReportError(f"name the assignment to export with --assignment (graded so far: {names})")
        return read(found[0])
    path = report_path(course_dir, assignment)
    if not path.exists():
        raise ReportError(f"{assignment} has not been graded yet: run `python -m autograder grade {assignment}` first")
    return read(path)
