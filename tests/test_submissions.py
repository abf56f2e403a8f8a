"""Tests of autograder.submissions: every form a submission arrives in, and every bad one."""

from __future__ import annotations

import os
import stat
import zipfile
from pathlib import Path

import pytest

from autograder import submissions
from autograder.submissions import Submission, SubmissionPathError, collect, open_submissions, sanitise_id

A = "ps1_mdp_review"
NOTEBOOK = '{"cells": [], "metadata": {}, "nbformat": 4, "nbformat_minor": 5}\n'


def write(path: Path, text: str = NOTEBOOK) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


def make_zip(path: Path, members: dict[str, str]) -> Path:
    with zipfile.ZipFile(path, "w") as zf:
        for name, text in members.items():
            zf.writestr(name, text)
    return path


def ids(found: list[Submission]) -> list[str]:
    return [s.student_id for s in found]


# --- nbgrader's layout ----------------------------------------------------------------


def test_course_layout_finds_every_student(tmp_path):
    """Without paths, every <course>/submitted/<id>/<assignment>/<assignment>.ipynb is a
    submission, students who only submitted another assignment are left out, and the
    result is sorted by id."""
    write(tmp_path / "submitted" / "bob" / A / f"{A}.ipynb")
    write(tmp_path / "submitted" / "alice" / A / f"{A}.ipynb")
    write(tmp_path / "submitted" / "carol" / "ps2_function_approximation" / "ps2_function_approximation.ipynb")
    found = collect(A, [], course_dir=tmp_path)
    assert ids(found) == ["alice", "bob"]
    assert found[0].notebook == tmp_path / "submitted" / "alice" / A / f"{A}.ipynb"
    assert str(found[0].notebook) in found[0].origin


def test_course_layout_one_student(tmp_path):
    """`student` keeps only that student's folder."""
    write(tmp_path / "submitted" / "alice" / A / f"{A}.ipynb")
    write(tmp_path / "submitted" / "bob" / A / f"{A}.ipynb")
    assert ids(collect(A, [], student="bob", course_dir=tmp_path)) == ["bob"]


def test_course_layout_takes_a_renamed_notebook_and_skips_checkpoints(tmp_path):
    """A student who renamed the notebook still counts when it is the only one in the
    folder; .ipynb_checkpoints copies are never mistaken for it."""
    write(tmp_path / "submitted" / "alice" / A / "my copy.ipynb")
    write(tmp_path / "submitted" / "alice" / A / ".ipynb_checkpoints" / f"{A}-checkpoint.ipynb")
    found = collect(A, [], course_dir=tmp_path)
    assert [(s.student_id, s.notebook.name) for s in found] == [("alice", "my copy.ipynb")]


def test_course_layout_errors(tmp_path):
    """A course without submitted/ and a student without a submission each say what was
    expected; a student's folder with several notebooks none of which is
    <assignment>.ipynb is not graded, says why, and the others are still graded."""
    with pytest.raises(SubmissionPathError, match=r"no nbgrader submissions folder .*<student_id>"):
        collect(A, [], course_dir=tmp_path)
    write(tmp_path / "submitted" / "alice" / A / f"{A}.ipynb")
    with pytest.raises(SubmissionPathError, match=r"student 'zoe' has no submission of ps1_mdp_review"):
        collect(A, [], student="zoe", course_dir=tmp_path)
    write(tmp_path / "submitted" / "bob" / A / "a.ipynb")
    write(tmp_path / "submitted" / "bob" / A / "b.ipynb")
    found = collect(A, [], course_dir=tmp_path)
    assert ids(found) == ["alice"]
    [bob] = found.not_graded
    assert bob.student_id == "bob"
    assert "several notebooks and none is ps1_mdp_review.ipynb: a.ipynb, b.ipynb" in bob.reason


def test_course_layout_with_no_submission_of_this_assignment(tmp_path):
    """A submitted/ folder that holds only other assignments is an error, not silence."""
    write(tmp_path / "submitted" / "alice" / "ps2" / "ps2.ipynb")
    with pytest.raises(SubmissionPathError, match="no submissions of ps1_mdp_review"):
        collect(A, [], course_dir=tmp_path)


def test_submitted_folder_given_as_a_path(tmp_path):
    """A submitted/ folder, a course folder holding one, and one student's
    submitted/<id>/<assignment>/ folder are all recognised as nbgrader's layout."""
    write(tmp_path / "course" / "submitted" / "alice" / A / f"{A}.ipynb")
    write(tmp_path / "course" / "submitted" / "bob" / A / f"{A}.ipynb")
    write(tmp_path / "course" / "submitted" / "bob" / "ps2" / "ps2.ipynb")
    assert ids(collect(A, [tmp_path / "course" / "submitted"])) == ["alice", "bob"]
    assert ids(collect(A, [tmp_path / "course"])) == ["alice", "bob"]
    assert ids(collect(A, [tmp_path / "course" / "submitted" / "bob" / A])) == ["bob"]


def test_each_submission_knows_the_folder_it_was_found_in(tmp_path):
    """found_in (what the grader hides from every worker) is one folder for a whole class:
    nbgrader's submitted/, the folder given, the folder zips are extracted into, or a
    notebook's own folder when it is given alone; and the command hides those and the
    course folder, not a folder per student."""
    from autograder.__main__ import protected_folders

    course = tmp_path / "course"
    for student in ("alice", "bob"):
        write(course / "submitted" / student / A / f"{A}.ipynb")
        write(tmp_path / "download" / student / "answers.ipynb")
    assert {s.found_in for s in collect(A, [], course_dir=course)} == {course / "submitted"}
    assert {s.found_in for s in collect(A, [tmp_path / "download"])} == {tmp_path / "download"}
    alone = write(tmp_path / "loose" / "carol.ipynb")
    assert [s.found_in for s in collect(A, [alone])] == [tmp_path / "loose"]
    archive = make_zip(tmp_path / "lms.zip", {"dave/a.ipynb": NOTEBOOK, "erin/a.ipynb": NOTEBOOK})
    with open_submissions(A, [archive, tmp_path / "download"]) as found:
        extracted = {s.found_in for s in found if s.student_id in ("dave", "erin")}
        assert len(extracted) == 1 and all(
            s.notebook.is_relative_to(*extracted) for s in found if s.student_id in ("dave", "erin")
        )
        assert protected_folders(found, course) == sorted(
            {course.resolve(), (tmp_path / "download").resolve(), next(iter(extracted)).resolve()}
        )


# --- notebooks and folders ------------------------------------------------------------


def test_single_notebook_ids(tmp_path):
    """A notebook's id is its name without the assignment's name, or the Canvas or
    Moodle id in it; a single notebook takes the id given as `student`."""
    assert ids(collect(A, [write(tmp_path / "alice.ipynb")])) == ["alice"]
    assert ids(collect(A, [write(tmp_path / f"bob_{A}.ipynb")])) == ["bob"]
    assert ids(collect(A, [write(tmp_path / f"doejane_12345_67890_{A}.ipynb")])) == ["doejane_12345"]
    assert ids(collect(A, [write(tmp_path / f"doejane_LATE_12345_67891_{A}-1.ipynb")])) == ["doejane_12345"]
    moodle = write(tmp_path / f"Jane Doe_555_assignsubmission_file_{A}.ipynb")
    assert ids(collect(A, [moodle])) == ["Jane_Doe_555"]
    plain = write(tmp_path / f"{A}.ipynb")
    assert ids(collect(A, [plain], student="erin")) == ["erin"]


def test_student_selects_among_several(tmp_path):
    """With several notebooks, or a folder, `student` selects (notebooks without an id
    are then ignored); a student not among them is an error that lists who is, and a
    folder's single notebook is never renamed to `student`."""
    alice, bob = write(tmp_path / "alice.ipynb"), write(tmp_path / "bob.ipynb")
    write(tmp_path / f"{A}.ipynb")
    assert ids(collect(A, [alice, bob], student="bob")) == ["bob"]
    assert ids(collect(A, [tmp_path], student="bob")) == ["bob"]
    with pytest.raises(SubmissionPathError, match="no submission of student 'zoe'.*alice, bob"):
        collect(A, [alice, bob], student="zoe")
    write(tmp_path / "only" / "bob.ipynb")
    with pytest.raises(SubmissionPathError, match="no submission of student 'alice' among these; found: bob"):
        collect(A, [tmp_path / "only"], student="alice")


def test_notebook_without_an_id(tmp_path):
    """A notebook named only after the assignment says how to name its student."""
    plain = write(tmp_path / f"{A}.ipynb")
    with pytest.raises(SubmissionPathError, match=r"cannot tell whose notebook .*\(--student\)"):
        collect(A, [plain])


def test_folder_of_student_folders(tmp_path):
    """`<id>/<anything>.ipynb`: the outermost folder names the student; the folder is
    searched recursively and hidden folders, checkpoints and __MACOSX are skipped."""
    write(tmp_path / "subs" / "alice" / "work" / "answers.ipynb")
    write(tmp_path / "subs" / "bob" / f"{A}.ipynb")
    write(tmp_path / "subs" / "bob" / ".ipynb_checkpoints" / f"{A}-checkpoint.ipynb")
    write(tmp_path / "subs" / "__MACOSX" / "bob" / f"._{A}.ipynb")
    write(tmp_path / "subs" / "notes.txt", "not a notebook")
    found = collect(A, [tmp_path / "subs"])
    assert ids(found) == ["alice", "bob"]
    assert found[0].origin.endswith("alice/work/answers.ipynb")


def test_folder_of_canvas_files_inside_a_wrapper_folder(tmp_path):
    """Canvas file names name their students at the top level of the folder given; a
    folder around them is one entry, so it is read as one student's folder holding two
    notebooks: not graded, with a reason that says to give the class's folder itself."""
    write(tmp_path / "download" / "all" / f"doejane_1_2_{A}.ipynb")
    write(tmp_path / "download" / "all" / f"smithjohn_3_4_{A}.ipynb")
    assert ids(collect(A, [tmp_path / "download" / "all"])) == ["doejane_1", "smithjohn_3"]
    wrapped = collect(A, [tmp_path / "download"])
    assert ids(wrapped) == []
    assert [
        (n.student_id, "a folder of a whole class is given as the path itself" in n.reason) for n in wrapped.not_graded
    ] == [("all", True)]


def test_ids_are_sanitised():
    """Ids keep only [A-Za-z0-9_.-]: accents dropped, other runs become one _, and no
    leading or trailing punctuation (so never '..')."""
    assert sanitise_id("José Ñúñez") == "Jose_Nunez"
    assert sanitise_id("a b/c\\d") == "a_b_c_d"
    assert sanitise_id("../..") == ""
    assert sanitise_id("-x.y_z-") == "x.y_z"
    assert submissions.id_from_parts(["Zoë Ölund_77_assignsubmission_file_", "x.ipynb"], A) == "Zoe_Olund_77"


def test_invalid_explicit_student():
    """An explicit student id must already be a valid id; the error suggests one."""
    with pytest.raises(ValueError, match="'jane doe' is not a valid student id.*'jane_doe'"):
        collect(A, [], student="jane doe")


def test_duplicate_ids_name_both_files(tmp_path):
    """Two submissions of one student (here differing only in case, as a macOS disk would
    merge them) are neither graded, each naming the other; a student's folder holding two
    notebooks is not graded and names both; the run goes on for everyone else."""
    first = write(tmp_path / "Alice.ipynb")
    second = write(tmp_path / "more" / "alice.ipynb")
    bob = write(tmp_path / "bob.ipynb")
    found = collect(A, [first, second, bob])
    assert ids(found) == ["bob"]
    assert [(n.origin, n.student_id) for n in found.not_graded] == [(str(first), "Alice"), (str(second), "alice")]
    assert all(n.reason.startswith("two submissions for student") for n in found.not_graded)
    assert str(second) in found.not_graded[0].reason and str(first) in found.not_graded[1].reason
    write(tmp_path / "moodle" / "Jane Doe_5_assignsubmission_file_" / "a.ipynb")
    write(tmp_path / "moodle" / "Jane Doe_5_assignsubmission_file_" / "b.ipynb")
    write(tmp_path / "moodle" / "John Roe_6_assignsubmission_file_" / "a.ipynb")
    found = collect(A, [tmp_path / "moodle"])
    assert ids(found) == ["John_Roe_6"]
    [jane] = found.not_graded
    assert jane.student_id == "Jane_Doe_5" and "several notebooks (a.ipynb, b.ipynb)" in jane.reason


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda d: d / "missing.ipynb", r"missing.ipynb does not exist; expected a notebook \(.ipynb\), a folder"),
        (lambda d: write(d / "notes.txt", "x"), r"notes.txt is neither a notebook, a folder nor a zip; expected"),
        (lambda d: (d / "empty").mkdir() or d / "empty", r"empty holds no notebooks \(.ipynb files\); expected"),
        (lambda d: make_zip(d / "nothing.zip", {"readme.txt": "x"}), r"nothing.zip holds no notebooks"),
        (lambda d: write(d / "broken.zip", "not a zip"), r"broken.zip is not a readable zip archive"),
    ],
    ids=["missing", "wrong-kind", "empty-folder", "zip-without-notebook", "not-a-zip"],
)
def test_bad_paths(tmp_path, make, message):
    """Each kind of wrong path is a SubmissionPathError that says what was expected."""
    path = make(tmp_path)
    with pytest.raises(SubmissionPathError, match=message):
        with open_submissions(A, [path]):
            pass


# --- zips ----------------------------------------------------------------------------


def test_canvas_zip(tmp_path):
    """Canvas's flat download: one file per student, named name_userid_submissionid_file."""
    archive = make_zip(
        tmp_path / "canvas.zip",
        {
            f"doejane_12345_67890_{A}.ipynb": NOTEBOOK,
            f"smithjohn_late_222_333_{A}-1.ipynb": NOTEBOOK,
        },
    )
    with open_submissions(A, [archive]) as found:
        assert ids(found) == ["doejane_12345", "smithjohn_222"]
        assert all(s.notebook.is_file() for s in found)
        assert found[0].origin == f"{archive}:doejane_12345_67890_{A}.ipynb"
        extracted = found[0].notebook
    assert not extracted.exists(), "the extraction is removed when the with block ends"


def test_moodle_zip(tmp_path):
    """Moodle's download in folders: "Full Name_participantid_assignsubmission_file_/"."""
    archive = make_zip(
        tmp_path / "moodle.zip",
        {
            "Jane Doe_12345_assignsubmission_file_/ps1.ipynb": NOTEBOOK,
            "John Smith_678_assignsubmission_file_/work/ps1_mdp_review.ipynb": NOTEBOOK,
            "John Smith_678_assignsubmission_file_/readme.txt": "x",
        },
    )
    with open_submissions(A, [archive]) as found:
        assert ids(found) == ["Jane_Doe_12345", "John_Smith_678"]


def test_zip_of_nbgrader_layout_and_of_plain_files(tmp_path):
    """A zip of a submitted/ folder keeps nbgrader's ids; a zip of <id>.ipynb files and
    <id>/ folders, with Windows backslashes and a "./" entry, uses the plain rules."""
    nbgrader_zip = make_zip(
        tmp_path / "nbgrader.zip",
        {
            f"submitted/alice/{A}/{A}.ipynb": NOTEBOOK,
            f"submitted/bob/{A}/{A}.ipynb": NOTEBOOK,
            "submitted/bob/ps2/ps2.ipynb": NOTEBOOK,
        },
    )
    plain_zip = make_zip(
        tmp_path / "plain.zip",
        {
            "./": "",
            "carol.ipynb": NOTEBOOK,
            "dave\\answers.ipynb": NOTEBOOK,
            "__MACOSX/._carol.ipynb": "resource fork",
        },
    )
    with open_submissions(A, [nbgrader_zip, plain_zip]) as found:
        assert ids(found) == ["alice", "bob", "carol", "dave"]
        assert found[0].origin == f"{nbgrader_zip}:submitted/alice/{A}/{A}.ipynb"


def test_collect_without_workdir_refuses_a_zip(tmp_path):
    """collect() never extracts into a place nobody cleans: a zip needs a workdir."""
    archive = make_zip(tmp_path / "a.zip", {"alice.ipynb": NOTEBOOK})
    with pytest.raises(SubmissionPathError, match="open_submissions"):
        collect(A, [archive])
    workdir = tmp_path / "work"
    workdir.mkdir()
    found = collect(A, [archive], workdir=workdir)
    assert found[0].notebook.is_relative_to(workdir)


@pytest.mark.parametrize(
    "name, message",
    [
        ("../evil.ipynb", "leaves the archive's folder"),
        ("alice/../../evil.ipynb", "leaves the archive's folder"),
        ("..\\evil.ipynb", "leaves the archive's folder"),
        ("/etc/evil.ipynb", "absolute path"),
        ("C:/evil.ipynb", "absolute path"),
    ],
)
def test_zip_slip_refused(tmp_path, name, message):
    """A member that would be written outside the extraction folder refuses the whole
    archive, and nothing lands outside it."""
    archive = make_zip(tmp_path / "evil.zip", {"alice.ipynb": NOTEBOOK, name: NOTEBOOK})
    with pytest.raises(SubmissionPathError, match=message):
        with open_submissions(A, [archive]):
            pass
    assert not (tmp_path / "evil.ipynb").exists()


def test_zip_symlink_refused(tmp_path):
    """A symbolic link member is refused: extracting it could point anywhere."""
    archive = tmp_path / "link.zip"
    with zipfile.ZipFile(archive, "w") as zf:
        zf.writestr("alice.ipynb", NOTEBOOK)
        link = zipfile.ZipInfo("bob.ipynb")
        link.external_attr = (stat.S_IFLNK | 0o777) << 16
        zf.writestr(link, "/etc/passwd")
    with pytest.raises(SubmissionPathError, match="symbolic link, bob.ipynb"):
        with open_submissions(A, [archive]):
            pass


def test_oversize_zip_refused(tmp_path, monkeypatch):
    """Archives past the byte or member caps are refused before anything is written."""
    archive = make_zip(tmp_path / "big.zip", {"alice.ipynb": NOTEBOOK + " " * 5000, "bob.ipynb": NOTEBOOK})
    monkeypatch.setattr(submissions, "MAX_ARCHIVE_BYTES", 1000)
    with pytest.raises(SubmissionPathError, match="more than the 0 MB allowed"):
        with open_submissions(A, [archive]):
            pass
    monkeypatch.setattr(submissions, "MAX_ARCHIVE_BYTES", 10**6)
    monkeypatch.setattr(submissions, "MAX_ARCHIVE_MEMBERS", 1)
    with pytest.raises(SubmissionPathError, match="has 2 members, more than the 1 allowed"):
        with open_submissions(A, [archive]):
            pass


def test_understated_member_size_is_refused(tmp_path, monkeypatch):
    """A member whose header understates its size cannot slip past the size cap:
    zipfile stops at the declared size, and the archive is refused as unreadable."""
    archive = make_zip(tmp_path / "a.zip", {"alice.ipynb": NOTEBOOK + " " * 5000})
    real_infolist = zipfile.ZipFile.infolist

    def understated(self):
        members = real_infolist(self)
        for info in members:
            info.file_size = 10
        return members

    monkeypatch.setattr(zipfile.ZipFile, "infolist", understated)
    into = tmp_path / "into"
    into.mkdir()
    with pytest.raises(SubmissionPathError, match="not a readable zip archive"):
        submissions.extract_notebooks(archive, into)
    assert (into / "alice.ipynb").stat().st_size <= 10


def test_zip_with_a_member_twice_refused(tmp_path):
    """Two members with one name (here via a backslash) are refused, not overwritten."""
    archive = make_zip(tmp_path / "twice.zip", {"alice/a.ipynb": NOTEBOOK, "alice\\a.ipynb": NOTEBOOK})
    with pytest.raises(SubmissionPathError, match="twice"):
        with open_submissions(A, [archive]):
            pass


def test_nothing_is_executed_or_parsed(tmp_path):
    """collect only finds files: a notebook that is not even JSON is still a submission
    (reporting it malformed is notebook.py's job)."""
    found = collect(A, [write(tmp_path / "alice.ipynb", "import os; os.remove('x')")])
    assert ids(found) == ["alice"]
    assert os.path.getsize(found[0].notebook) > 0
