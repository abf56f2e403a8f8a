"""Submissions are what the instructor collected, nothing else.

Each test stages what a motivated student could put inside their own submission (or
name it) and checks that it changes nothing for anyone else: ids come only from the
top level the instructor's tool made, links are refused, and whatever is not graded is
listed with its reason while the others are graded. These tests only find files
(collect()), and one runs the command on submissions none of which can be graded, so
that nothing is graded anywhere here.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
from test_submissions import NOTEBOOK, A, ids, make_zip, write

from autograder.submissions import collect, open_submissions

VIC = "Vic Tim_123_assignsubmission_file_"
MALLORY = "Mallory Max_999_assignsubmission_file_"


def refused(found) -> dict[str | None, str]:
    """The reason each submission not graded is not, by student id."""
    return {item.student_id: item.reason for item in found.not_graded}


def a_solution(tmp_path: Path) -> Path:
    """A file standing for the instructor's solution, outside the submissions."""
    return write(tmp_path / "instructor" / "solutions" / f"{A}.ipynb", NOTEBOOK.replace("[]", '[{"x": 1}]'))


# --- links --------------------------------------------------------------------------


def test_symlinked_notebook_is_not_graded(tmp_path):
    """A notebook that is a symbolic link (here to the solution) is not graded as the
    student's, anywhere in a folder given; the reason says links are not followed."""
    solution = a_solution(tmp_path)
    write(tmp_path / "class" / "alice.ipynb")
    (tmp_path / "class" / "bob.ipynb").symlink_to(solution)
    write(tmp_path / "class" / "carol" / "work" / "notes.txt", "x")
    (tmp_path / "class" / "carol" / "work" / "answers.ipynb").symlink_to(solution)
    found = collect(A, [tmp_path / "class"])
    assert ids(found) == ["alice"]
    assert set(refused(found)) == {"bob", "carol"}
    assert all("symbolic link" in reason and "not followed" in reason for reason in refused(found).values())


def test_symlinked_folders_are_not_graded(tmp_path):
    """A student's folder that is a link, or that holds a linked folder (which could hold
    any notebook on the machine), is not graded."""
    (tmp_path / "instructor" / "solutions").mkdir(parents=True)
    write(tmp_path / "instructor" / "solutions" / "answers.ipynb")
    write(tmp_path / "class" / "alice" / "a.ipynb")
    (tmp_path / "class" / "bob").symlink_to(tmp_path / "instructor" / "solutions")
    (tmp_path / "class" / "carol").mkdir()
    (tmp_path / "class" / "carol" / "deep").symlink_to(tmp_path / "instructor" / "solutions")
    found = collect(A, [tmp_path / "class"])
    assert ids(found) == ["alice"]
    assert set(refused(found)) == {"bob", "carol"} and "symbolic link" in refused(found)["carol"]


def test_symlinks_in_nbgrader_layout_are_not_graded(tmp_path):
    """In nbgrader's submitted/, a linked notebook, a linked <assignment>/ folder and a
    linked student folder are each not graded; the real submission still is; and a
    linked one picked with `student` is listed, not graded."""
    solution = a_solution(tmp_path)
    submitted = tmp_path / "course" / "submitted"
    write(submitted / "alice" / A / f"{A}.ipynb")
    (submitted / "bob" / A).mkdir(parents=True)
    (submitted / "bob" / A / f"{A}.ipynb").symlink_to(solution)
    (submitted / "carol").mkdir()
    (submitted / "carol" / A).symlink_to(solution.parent)
    (submitted / "dave").symlink_to(tmp_path / "instructor")
    found = collect(A, [], course_dir=tmp_path / "course")
    assert ids(found) == ["alice"]
    assert set(refused(found)) == {"bob", "carol", "dave"}
    only_bob = collect(A, [], student="bob", course_dir=tmp_path / "course")
    assert ids(only_bob) == [] and set(refused(only_bob)) == {"bob"}


def test_symlinked_notebook_given_alone_is_not_graded(tmp_path):
    """Even a notebook path given on its own is not followed when it is a link."""
    link = tmp_path / "alice.ipynb"
    link.symlink_to(a_solution(tmp_path))
    found = collect(A, [link])
    assert ids(found) == [] and "symbolic link" in refused(found)["alice"]


def test_hard_linked_notebook_is_not_graded(tmp_path):
    """A notebook that is one more name of a file elsewhere (a hard link) is not graded."""
    solution = a_solution(tmp_path)
    write(tmp_path / "class" / "alice.ipynb")
    os.link(solution, tmp_path / "class" / "bob.ipynb")
    found = collect(A, [tmp_path / "class"])
    assert ids(found) == ["alice"] and "hard link" in refused(found)["bob"]


# --- the layout comes from the top level ------------------------------------------------


def test_a_student_folder_holding_an_assignment_folder_skips_nobody(tmp_path):
    """A student's own folder holding an <assignment>/ subfolder does not turn the whole
    folder into nbgrader's layout: every student is graded, under their own id."""
    write(tmp_path / "class" / "alice" / "a.ipynb")
    write(tmp_path / "class" / "bob" / "b.ipynb")
    write(tmp_path / "class" / "mallory" / A / f"{A}.ipynb")
    assert ids(collect(A, [tmp_path / "class"])) == ["alice", "bob", "mallory"]


def test_a_student_folder_named_submitted_is_a_student(tmp_path):
    """A student's folder named like nbgrader's submitted/ beside other students' is one
    student's folder, not the layout of the whole class."""
    write(tmp_path / "class" / "alice" / "a.ipynb")
    write(tmp_path / "class" / "submitted" / "vic" / A / f"{A}.ipynb")
    assert ids(collect(A, [tmp_path / "class"])) == ["alice", "submitted"]


def test_a_course_folder_is_read_as_nbgrader_layout(tmp_path):
    """A course folder (submitted/ beside nbgrader's own folders, or with its gradebook)
    is graded from submitted/ only: the notebooks in source/, autograded/ and a folder
    of the instructor's own are nobody's."""
    course = tmp_path / "course"
    write(course / "submitted" / "alice" / A / f"{A}.ipynb")
    write(course / "autograded" / "alice" / A / f"{A}.ipynb")
    write(course / "source" / A / f"{A}.ipynb")
    write(course / "gradebook.db", "")
    found = collect(A, [course])
    assert ids(found) == ["alice"] and found.not_graded == []
    write(course / "notes" / "lecture.ipynb")  # a folder of the instructor's own beside them
    assert ids(collect(A, [course])) == ["alice"]


def test_moodle_folder_holding_another_students_folder(tmp_path):
    """A Moodle submission holding `Vic Tim_123_.../<assignment>/x.ipynb` counts as its
    own student's, in a folder, in one zip with Vic Tim's, and in a later zip on its own:
    it never refuses the run, never skips Vic Tim and is never graded as Vic Tim's."""
    inner = f"{MALLORY}/{VIC}/{A}/x.ipynb"
    write(tmp_path / "moodle" / VIC / "ps1.ipynb")
    write(tmp_path / "moodle" / inner)
    assert ids(collect(A, [tmp_path / "moodle"])) == ["Mallory_Max_999", "Vic_Tim_123"]
    together = make_zip(tmp_path / "all.zip", {f"{VIC}/ps1.ipynb": NOTEBOOK, inner: NOTEBOOK})
    later = make_zip(tmp_path / "late.zip", {inner: NOTEBOOK})
    with open_submissions(A, [together]) as found:
        assert ids(found) == ["Mallory_Max_999", "Vic_Tim_123"] and found.not_graded == []
    with open_submissions(A, [later]) as found:
        assert ids(found) == ["Mallory_Max_999"]


@pytest.mark.parametrize(
    "path, owner",
    [
        (f"{MALLORY}/{VIC}ps1.ipynb", "Mallory_Max_999"),  # a Moodle-named file in one's own folder
        (f"mallory_999_888_{VIC}.ipynb", "mallory_999"),  # a Moodle name after a Canvas prefix
        (f"mallory/doejane_1_2_{A}.ipynb", "mallory"),  # a Canvas name in a plain student folder
    ],
    ids=["moodle-in-moodle", "moodle-in-canvas", "canvas-in-folder"],
)
def test_a_notebook_named_like_another_students_lms_file(tmp_path, path, owner):
    """A student who names a file like another student's LMS entry is still only
    themselves: the id is the top-level entry's, whose LMS prefix comes first."""
    write(tmp_path / "download" / path)
    write(tmp_path / "download" / f"doejane_1_2_{A}.ipynb")
    assert ids(collect(A, [tmp_path / "download"])) == sorted([owner, "doejane_1"])


# --- what is not graded is listed, and the run goes on -----------------------------------


def test_a_zip_inside_a_students_folder_is_listed(tmp_path):
    """A student folder holding only a zip is not opened, and is listed as not graded."""
    write(tmp_path / "class" / "alice" / "a.ipynb")
    with zipfile.ZipFile(tmp_path / "class" / "bob.zip", "w") as zf:
        zf.writestr("bob.ipynb", NOTEBOOK)
    (tmp_path / "class" / "carol").mkdir()
    (tmp_path / "class" / "bob.zip").rename(tmp_path / "class" / "carol" / "work.zip")
    found = collect(A, [tmp_path / "class"])
    assert ids(found) == ["alice"]
    assert "no notebook" in refused(found)["carol"]
    assert "zip inside a submission is not opened" in refused(found)["carol"]


def test_names_that_give_no_id_are_listed(tmp_path):
    """A top-level entry whose name sanitises to nothing (`...`, `%%`) or is only the
    assignment's name is listed as not graded; the others are graded."""
    write(tmp_path / "class" / "alice.ipynb")
    write(tmp_path / "class" / "%%" / "a.ipynb")
    write(tmp_path / "class" / f"{A}.ipynb")
    found = collect(A, [tmp_path / "class"])
    assert ids(found) == ["alice"]
    assert [item.student_id for item in found.not_graded] == [None, None]
    assert all("its name says whose it is not" in item.reason for item in found.not_graded)


def test_two_zips_with_one_student(tmp_path):
    """The same student in two zips given together: neither copy is graded (which is the
    real one is the instructor's call), both are listed, the rest are graded."""
    first = make_zip(tmp_path / "one.zip", {f"{VIC}/a.ipynb": NOTEBOOK, "alice/a.ipynb": NOTEBOOK})
    second = make_zip(tmp_path / "two.zip", {f"{VIC}/b.ipynb": NOTEBOOK})
    with open_submissions(A, [first, second]) as found:
        assert ids(found) == ["alice"]
        assert [item.origin for item in found.not_graded] == [f"{first}:{VIC}/a.ipynb", f"{second}:{VIC}/b.ipynb"]
        assert all("two submissions for student 'Vic_Tim_123'" in item.reason for item in found.not_graded)


def test_a_refused_copy_does_not_block_the_real_one(tmp_path):
    """A student's notebook in one folder and a refused entry of the same id (a link) in
    another: the notebook is graded, the link is listed; only two notebooks clash."""
    write(tmp_path / "first" / "vic.ipynb")
    (tmp_path / "second").mkdir()
    (tmp_path / "second" / "vic.ipynb").symlink_to(a_solution(tmp_path))
    found = collect(A, [tmp_path / "first", tmp_path / "second"])
    assert ids(found) == ["vic"] and found[0].notebook == tmp_path / "first" / "vic.ipynb"
    assert [(item.origin, "symbolic link" in item.reason) for item in found.not_graded] == [
        (str(tmp_path / "second" / "vic.ipynb"), True)
    ]


def test_a_students_wrong_file_is_listed(tmp_path):
    """An LMS-named file that is not a notebook (a student who handed in a .py) is listed,
    unless its student handed in a notebook too (a text entry beside it, say)."""
    write(tmp_path / "canvas" / f"doejane_1_2_{A}.ipynb")
    write(tmp_path / "canvas" / "doejane_1_3_onlinetext.html", "<p>hi</p>")
    write(tmp_path / "canvas" / "smithjohn_3_4_answers.py", "print(1)")
    write(tmp_path / "canvas" / "readme.txt", "not anyone's")
    found = collect(A, [tmp_path / "canvas"])
    assert ids(found) == ["doejane_1"]
    assert refused(found) == {"smithjohn_3": "not a notebook (.ipynb)"}


def test_the_command_lists_what_it_did_not_grade(tmp_path):
    """`grade` on a folder whose every submission is refused (a student folder with two
    notebooks, a linked notebook) exits 0 without grading, prints each one not graded
    with its reason in the summary, and writes them under "not_graded" with --json."""
    write(tmp_path / "class" / "alice" / "a.ipynb")
    write(tmp_path / "class" / "alice" / "b.ipynb")
    (tmp_path / "class" / "bob.ipynb").symlink_to(a_solution(tmp_path))
    report = tmp_path / "scores.json"
    completed = subprocess.run(
        [
            sys.executable,
            "-m",
            "autograder",
            "grade",
            A,
            str(tmp_path / "class"),
            "--course",
            str(tmp_path / "course"),
            "--json",
            str(report),
        ],
        cwd=Path(__file__).resolve().parent.parent,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert completed.returncode == 0, completed.stderr
    lines = completed.stdout.splitlines()
    assert "not graded (2):" in lines
    assert any(line.startswith("  alice: ") and "several notebooks (a.ipynb, b.ipynb)" in line for line in lines)
    assert any(line.startswith("  bob: ") and "symbolic link" in line for line in lines)
    document = json.loads(report.read_text())
    assert document["students"] == {}
    assert [(item["student_id"], item["origin"]) for item in document["not_graded"]] == [
        ("alice", str(tmp_path / "class" / "alice")),
        ("bob", str(tmp_path / "class" / "bob.ipynb")),
    ]
    assert not (tmp_path / "course" / "autograded").exists()
