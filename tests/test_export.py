"""Tests of autograder.export: the CSV's status column, Gradescope's results.json, and
the checks on a report file."""

from __future__ import annotations

import csv
import json

import pytest

from autograder import export, reports
from autograder.reports import ReportError
from autograder.results import PartResult, StudentResult, report_json


def part(grade_id, score, max_score, status, message=""):
    return PartResult(grade_id, score, max_score, status, message)


@pytest.fixture
def report() -> dict:
    """alice passes q1 and fails q2; bob ran but scored a real 0 (a timeout and a
    missing class); carol's notebook could not be graded at all."""
    alice = StudentResult(
        "alice",
        parts={
            "q1": part("q1", 3, 3, "passed"),
            "q2": part("q2", 0.5, 2, "failed", "the Q-value of (1, walk) differed"),
        },
    )
    bob = StudentResult("bob", parts={"q1": part("q1", 0, 3, "timeout"), "q2": part("q2", 0, 2, "missing")})
    doc = report_json("ps1_mdp_review", [alice, bob])
    doc["students"]["carol"] = {
        "score": 0.0,
        "max_score": 0.0,
        "parts": {},
        "error": "the notebook is not valid JSON (line 3)",
    }
    return doc


def read_csv(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


# --- CSV ------------------------------------------------------------------------------------


def test_csv_tells_a_real_zero_from_no_submission_and_failed_grading(report, tmp_path):
    """One row per student, roster students without a submission included: a real 0 is
    "graded" with score 0, a roster student without a submission is "not submitted" and
    a submission that could not be graded is "grading failed", both with empty scores."""
    out = tmp_path / "grades.csv"
    export.write_csv(report, out, roster=["alice", "bob", "carol", "dave"])
    rows = read_csv(out)
    assert list(rows[0]) == ["student_id", "assignment", "score", "max_score", "status", "q1", "q2"]
    by_id = {row["student_id"]: row for row in rows}
    assert [row["student_id"] for row in rows] == ["alice", "bob", "carol", "dave"]
    assert by_id["alice"] == {
        "student_id": "alice",
        "assignment": "ps1_mdp_review",
        "score": "3.5",
        "max_score": "5",
        "status": "graded",
        "q1": "3",
        "q2": "0.5",
    }
    assert (by_id["bob"]["status"], by_id["bob"]["score"], by_id["bob"]["q1"]) == ("graded", "0", "0")
    assert (by_id["carol"]["status"], by_id["carol"]["score"], by_id["carol"]["q1"]) == ("grading failed", "", "")
    assert (by_id["dave"]["status"], by_id["dave"]["score"], by_id["dave"]["max_score"]) == ("not submitted", "", "5")


def test_csv_lists_submissions_missing_from_the_roster(report, tmp_path):
    """A student who submitted but is not on the roster is still a row, so an id that
    does not match the roster shows up; without a roster, every submission is a row."""
    out = tmp_path / "grades.csv"
    export.write_csv(report, out, roster=["alice"])
    assert [row["student_id"] for row in read_csv(out)] == ["alice", "bob", "carol"]
    export.write_csv(report, out)
    assert len(read_csv(out)) == 3


def test_csv_replaces_the_file_whole(report, tmp_path):
    """An existing export is replaced, and no temporary file is left next to it."""
    out = tmp_path / "grades.csv"
    out.write_text("old\n")
    export.write_csv(report, out)
    assert out.read_text().startswith("student_id,")
    assert [p.name for p in tmp_path.iterdir()] == ["grades.csv"]


# --- Gradescope --------------------------------------------------------------------------------


def test_gradescope_results_shape(report, tmp_path):
    """One student's results.json in Gradescope's format: the total, and one test per
    part whose status is passed or failed and whose output is the feedback message (or
    a plain sentence for the status when there is none)."""
    written = export.write_gradescope(report, tmp_path, student="alice")
    assert written == tmp_path / "results.json"
    results = json.loads(written.read_text())
    assert set(results) == {"score", "output", "tests"}
    assert results["score"] == 3.5
    assert results["tests"] == [
        {"name": "q1", "score": 3.0, "max_score": 3.0, "status": "passed", "output": ""},
        {
            "name": "q2",
            "score": 0.5,
            "max_score": 2.0,
            "status": "failed",
            "output": "the Q-value of (1, walk) differed",
        },
    ]
    bob = export.gradescope_results(report, "bob")
    assert [t["status"] for t in bob["tests"]] == ["failed", "failed"]
    assert bob["tests"][0]["output"] == export.STATUS_TEXT["timeout"]


def test_gradescope_for_a_submission_that_could_not_be_graded(report, tmp_path):
    """A grading failure scores 0 with the reason as the output, and no tests."""
    path = tmp_path / "out" / "carol.json"
    export.write_gradescope(report, path, student="carol")
    results = json.loads(path.read_text())
    assert results == {
        "score": 0.0,
        "tests": [],
        "output": "Your submission could not be graded: the notebook is not valid JSON (line 3)",
    }


def test_gradescope_needs_one_student(report, tmp_path):
    """Gradescope grades one submission at a time: with several students, name one; an
    unknown one is an error that lists who is there; a one-student report needs no name."""
    with pytest.raises(ReportError, match="has 3 students; name the one"):
        export.write_gradescope(report, tmp_path)
    with pytest.raises(ReportError, match=r"'zoe' is not in the report.*alice, bob, carol"):
        export.write_gradescope(report, tmp_path, student="zoe")
    single = {"assignment": report["assignment"], "students": {"bob": report["students"]["bob"]}}
    results = json.loads(export.write_gradescope(single, tmp_path).read_text())
    assert results["score"] == 0.0 and len(results["tests"]) == 2


# --- reading a report ----------------------------------------------------------------------------


def test_load_report_round_trip(report, tmp_path):
    """A report written as JSON loads back unchanged."""
    path = tmp_path / "report.json"
    path.write_text(json.dumps(report))
    assert export.load_report(path) == report


def test_the_grader_writes_its_report_one_student_per_line(tmp_path):
    """The grader's report (written again after every student) is JSON with one line per
    student, in the order of their ids, and reads back as the results it was given."""
    alice = StudentResult("alice", parts={"q1": part("q1", 3, 3, "passed")})
    bob = StudentResult("bob", parts={"q1": part("q1", 0, 3, "failed", 'said "no",\nthen stopped')})
    reports.update(tmp_path, "ps1_mdp_review", [bob])
    reports.update(tmp_path, "ps1_mdp_review", [alice])
    text = reports.report_path(tmp_path, "ps1_mdp_review").read_text()
    assert [line.split(":")[0].strip() for line in text.splitlines()[1:3]] == ['"alice"', '"bob"']
    assert len(text.splitlines()) == 4
    assert reports.load(tmp_path, "ps1_mdp_review") == report_json("ps1_mdp_review", [alice, bob])


@pytest.mark.parametrize(
    "text, message",
    [
        ("{not json", r"is not JSON"),
        ("[]", r"the report should be an object with 'assignment' and 'students'"),
        ('{"students": {}}', r"assignment should be the assignment's name"),
        ('{"assignment": "a", "students": []}', r"students should be an object"),
        (
            '{"assignment": "a", "students": {"bob": {"score": "7", "max_score": 10, "parts": {}}}}',
            r"students.bob.score should be a number >= 0",
        ),
        (
            '{"assignment": "a", "students": {"bob": {"score": 1, "max_score": 1}}}',
            r"students.bob.parts should be an object",
        ),
        (
            '{"assignment": "a", "students": {"bob": {"score": 1, "max_score": 1, "parts": '
            '{"q1": {"score": 1, "max_score": 1, "status": "great"}}}}}',
            r"students.bob.parts.q1.status should be one of passed, failed",
        ),
        (
            '{"assignment": "a", "students": {"bob": {"score": 2, "max_score": 1, "parts": '
            '{"q1": {"score": 2, "max_score": 1, "status": "passed"}}}}}',
            r"students.bob.parts.q1.score should be at most max_score",
        ),
        (
            '{"assignment": "a", "students": {"bob": {"score": 0, "max_score": 0, "error": 3}}}',
            r"students.bob.error should be a message",
        ),
    ],
)
def test_load_report_says_what_is_wrong(tmp_path, text, message):
    """Each malformed report names the file and the first thing wrong in it."""
    path = tmp_path / "report.json"
    path.write_text(text)
    with pytest.raises(ReportError, match=message) as raised:
        export.load_report(path)
    assert str(path) in str(raised.value)


def test_load_report_missing_file(tmp_path):
    with pytest.raises(ReportError, match="cannot read the report"):
        export.load_report(tmp_path / "nope.json")


def test_error_entry_may_omit_parts(tmp_path):
    """A student the grader could not grade may have no parts at all."""
    report = {"assignment": "a", "students": {"bob": {"score": 0, "max_score": 0, "error": "unreadable"}}}
    export.validate_report(report)
    out = tmp_path / "g.csv"
    export.write_csv(report, out, roster=["amy"])
    assert [(r["student_id"], r["status"], r["max_score"]) for r in read_csv(out)] == [
        ("amy", "not submitted", ""),
        ("bob", "grading failed", ""),
    ]
