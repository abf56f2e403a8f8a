"""Finding the submissions to grade: who handed in which notebook.

The grader takes submissions in the forms an instructor actually has:

* nothing at all: nbgrader's own layout, `<course>/submitted/<student_id>/<assignment>/`
  holding `<assignment>.ipynb` (what `nbgrader collect` and `zip_collect` produce);
* a notebook, `alice.ipynb` or an LMS-named file;
* a folder of submissions: nbgrader's `submitted/` folder, a course folder holding one,
  one student's `submitted/<id>/<assignment>/`, or a folder with one entry (a notebook,
  or a folder holding one) per student, as an LMS download or the instructor makes it;
* a zip of any of these, as an LMS "download all submissions" gives it.

Ids come only from the level the instructor's tool created: the top level of the folder
or zip given, or nbgrader's `submitted/<student_id>/`; the layout too is read from that
level alone (submission_layout.py), and the id rules for one name are in
submission_ids.py. So nothing inside one student's submission can rename, skip or
overwrite another student.

A notebook given on its own takes the id given as `student`; otherwise `student` keeps
only that student's submission (a folder or zip never renames anyone).

Whatever is found but cannot be graded does not stop the run: it is listed, with the
reason, in `Submissions.not_graded` (the command prints it in its summary). That holds
symbolic and hard links, a student's folder with no notebook or with several, a name
that gives no id, and two notebooks with one id (compared case-insensitively, as a
macOS or Windows disk would): which of the two is the real one is the instructor's
call, not the grader's, so neither is graded. A path that holds nothing to grade at all
is an error (SubmissionPathError) that says what was expected.

Nothing here runs or even parses a notebook; reading the notebook is notebook.py's job.
Zips are read with care because an archive is student-influenced data: members that
would land outside the extraction folder (`../x`, absolute paths), symbolic links, and
archives past `MAX_ARCHIVE_BYTES` or `MAX_ARCHIVE_MEMBERS` are refused before anything
is written. Extracted notebooks live in a temporary folder that `open_submissions`
removes when its `with` block ends.
"""

from __future__ import annotations

import os
import re
import shutil
import stat
import tempfile
import zipfile
from collections import defaultdict
from contextlib import contextmanager
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Iterable, Iterator, Sequence

from .config import COURSE_DIR
from .submission_ids import check_student_id, id_from_parts, id_of_entry, sanitise_id  # noqa: F401 (re-exported)
from .submission_layout import Found, Tree, from_tree, notebook_found, skipped, student_notebook

#: The most bytes a zip may hold once uncompressed: a class's notebooks are a few MB each.
MAX_ARCHIVE_BYTES = 200 * 1024 * 1024
#: The most members (files and folders) a zip may hold.
MAX_ARCHIVE_MEMBERS = 10_000

EXPECTED = (
    "expected a notebook (.ipynb), a folder of notebooks, an LMS zip (.zip), "
    "or no path at all for nbgrader's <course>/submitted/<student_id>/<assignment>/<assignment>.ipynb"
)


class SubmissionPathError(ValueError):
    """A path that does not hold submissions the grader can take; the message says what it expected."""


@dataclass(frozen=True)
class Submission:
    """One student's notebook.

    origin: where the notebook came from, for messages (a path, or `archive.zip:member`);
        `notebook` may be a temporary copy extracted from a zip.
    found_in: the folder it was found in: the folder given, nbgrader's submitted/, the
        folder zips were extracted into, or the notebook's own folder when it was given
        alone. The grader hides these from every worker, so that no student's code can
        read another's notebook: one folder for a whole class, not one per student.
    """

    student_id: str
    notebook: Path
    origin: str
    found_in: Path


@dataclass(frozen=True)
class NotGraded:
    """A submission that was found but is not graded. origin: where it is (a path, or
    `archive.zip:member`); student_id: whose it is, None when that cannot be told;
    reason: why it is not graded and what would fix it, for the instructor."""

    origin: str
    student_id: str | None
    reason: str

    def to_json(self) -> dict:
        return {"origin": self.origin, "student_id": self.student_id, "reason": self.reason}


class Submissions(list):
    """The submissions to grade (a list of Submission, sorted by student id), and
    `not_graded`: every one found that is not graded, with why, in the order found."""

    def __init__(self, submissions: Iterable[Submission] = (), not_graded: Iterable[NotGraded] = ()):
        super().__init__(submissions)
        self.not_graded = list(not_graded)


# --- the two entry points ---------------------------------------------------------


@contextmanager
def open_submissions(
    assignment: str,
    paths: Sequence[Path] = (),
    *,
    student: str | None = None,
    course_dir: Path = COURSE_DIR,
) -> Iterator[Submissions]:
    """`collect` for use in a `with` block: zips are extracted into a temporary folder
    that is removed when the block ends, so the returned notebooks exist exactly as long
    as the block runs."""
    with tempfile.TemporaryDirectory(prefix="submissions-") as workdir:
        yield collect(assignment, paths, student=student, course_dir=course_dir, workdir=Path(workdir))


def collect(
    assignment: str,
    paths: Sequence[Path] = (),
    *,
    student: str | None = None,
    course_dir: Path = COURSE_DIR,
    workdir: Path | None = None,
) -> Submissions:
    """Every submission of `assignment` in `paths`, or in nbgrader's `submitted/` folder
    of `course_dir` when `paths` is empty; sorted by student id, with those not graded
    in `not_graded`.

    student: the student whose submission to keep; a notebook given on its own (the
        only path) is taken to be theirs, whatever its name.
    workdir: where zips are extracted; the caller owns it (use `open_submissions` to
        have a temporary one). Without it a zip is an error, so that no extraction is
        left behind unnoticed.
    Raises SubmissionPathError for a path that holds no submission, for a notebook
    given alone whose student cannot be told, and for a `student` found nowhere.
    """
    if student is not None:
        check_student_id(student)
    if paths:
        alone = len(paths) == 1 and Path(paths[0]).suffix.lower() == ".ipynb"
        owner = student if alone else None  # a notebook on its own is theirs, whatever its name
        found = [
            replace(item, found_in=_found_in(Path(path), workdir))
            for path in paths
            for item in _from_path(Path(path), assignment, workdir, owner)
        ]
        if alone and found[0].student_id is None:
            raise SubmissionPathError(f"cannot tell whose notebook {found[0].origin} is: {found[0].reason}")
    else:
        found = [
            replace(item, found_in=course_dir / "submitted") for item in _from_course(course_dir, assignment, student)
        ]
    if student is not None:
        found = _only(found, student)
    return _split_duplicates(found)


def _found_in(path: Path, workdir: Path | None) -> Path:
    """The folder that the submissions found at `path` are in (see Submission.found_in)."""
    if path.is_dir():
        return path
    return workdir if path.suffix.lower() == ".zip" and workdir is not None else path.parent


def _only(found: list[Found], student: str) -> list[Found]:
    """`student`'s submissions (graded or not) among `found`, ids compared as _split_duplicates
    compares them (case-insensitively); an error if there is none."""
    kept = [item for item in found if item.student_id is not None and item.student_id.casefold() == student.casefold()]
    if not kept:
        ids = ", ".join(sorted({item.student_id for item in found if item.student_id})) or "none"
        raise SubmissionPathError(f"no submission of student {student!r} among these; found: {ids}")
    return kept


def _split_duplicates(found: list[Found]) -> Submissions:
    """The Submissions of `found`: each notebook whose id no other notebook shares is
    graded; two or more with one id are all not graded, each naming the others, since
    grading either silently would be a guess. What was refused on the way is listed
    with its reason, and stops no notebook of the same id from being graded."""
    by_id: dict[str, list[Found]] = defaultdict(list)
    for item in found:
        if item.notebook is not None:
            by_id[item.student_id.casefold()].append(item)
    graded, not_graded = [], []
    for item in found:
        same = by_id[item.student_id.casefold()] if item.notebook is not None else [item]
        if len(same) > 1:
            others = " and ".join(other.origin for other in same if other is not item)
            not_graded.append(
                NotGraded(
                    item.origin,
                    item.student_id,
                    f"two submissions for student {item.student_id!r}: this one and {others}; "
                    "keep one (for a resubmission, the latest) and grade again",
                )
            )
        elif item.notebook is None:
            not_graded.append(NotGraded(item.origin, item.student_id, item.reason))
        else:
            graded.append(Submission(item.student_id, item.notebook, item.origin, item.found_in))
    return Submissions(sorted(graded, key=lambda s: s.student_id), not_graded)


# --- paths ------------------------------------------------------------------------


def _from_path(path: Path, assignment: str, workdir: Path | None, owner: str | None) -> list[Found]:
    """The submissions at one path given; owner: the id of a notebook given alone, if known."""
    if not path.exists() and not path.is_symlink():
        raise SubmissionPathError(f"{path} does not exist; {EXPECTED}")
    if path.is_dir():
        return _from_folder(path, assignment)
    suffix = path.suffix.lower()
    if suffix == ".ipynb":
        student_id = owner or id_of_entry(path.name, is_folder=False, assignment=assignment)
        return [notebook_found(path, str(path), student_id)]
    if suffix == ".zip":
        return _from_zip(path, assignment, workdir)
    raise SubmissionPathError(f"{path} is neither a notebook, a folder nor a zip; {EXPECTED}")


def _from_folder(folder: Path, assignment: str) -> list[Found]:
    """The submissions of a folder given: one student's nbgrader folder `<id>/<assignment>/`
    (recognised by its `<assignment>.ipynb`), or a folder of submissions."""
    if folder.name == assignment and (folder / f"{assignment}.ipynb").is_file():
        student_id = sanitise_id(folder.resolve().parent.name) or None
        return student_notebook(Tree(folder.parent, f"{folder.parent}{os.sep}"), folder, assignment, student_id)
    return _nonempty(from_tree(Tree(folder, f"{folder}{os.sep}"), assignment), folder)


def _nonempty(found: list[Found], where: Path | str) -> list[Found]:
    if not found:
        raise SubmissionPathError(f"{where} holds no notebooks (.ipynb files); {EXPECTED}")
    return found


# --- nbgrader's layout ------------------------------------------------------------


def _from_course(course_dir: Path, assignment: str, student: str | None) -> list[Found]:
    """nbgrader's `<course>/submitted/`, or only `student`'s folder in it."""
    submitted = course_dir / "submitted"
    layout = f"{submitted}{os.sep}<student_id>{os.sep}{assignment}{os.sep}{assignment}.ipynb"
    if not submitted.is_dir():
        raise SubmissionPathError(
            f"there is no nbgrader submissions folder {submitted}; expected {layout} "
            "(run `nbgrader collect` or `nbgrader zip_collect`), or give notebooks, folders or an LMS zip"
        )
    tree = Tree(submitted, f"{submitted}{os.sep}")
    found = from_tree(tree, assignment)
    if student is not None:
        found = [item for item in found if item.student_id == student]
        if not found:
            raise SubmissionPathError(f"student {student!r} has no submission of {assignment}; expected {layout}")
    elif not found:
        raise SubmissionPathError(f"no submissions of {assignment} in {submitted}; expected {layout}")
    return found


# --- zips -------------------------------------------------------------------------


def _from_zip(archive: Path, assignment: str, workdir: Path | None) -> list[Found]:
    if workdir is None:
        raise SubmissionPathError(
            f"{archive} is a zip: extract it with open_submissions(), or give collect() a workdir to extract into"
        )
    into = Path(tempfile.mkdtemp(prefix="zip-", dir=workdir))
    if not extract_notebooks(archive, into):
        raise SubmissionPathError(f"{archive} holds no notebooks (.ipynb files); expected an LMS download of notebooks")
    return _nonempty(from_tree(Tree(into, f"{archive}:"), assignment, is_archive=True), archive)


def extract_notebooks(archive: Path, into: Path) -> list[Path]:
    """Extract the notebooks of `archive` into the empty folder `into`; return them.

    The whole archive is checked first, and refused with a SubmissionPathError if any
    member would escape `into`, is a symbolic link, or if it is too big: an archive is
    data from outside, and a partial extraction of a hostile one helps nobody. The size
    check can trust the members' declared sizes because zipfile never reads past them
    (a member that holds more fails its CRC check and is refused as unreadable). Only
    .ipynb members are written; a zip inside the zip is not opened.
    """
    try:
        with zipfile.ZipFile(archive) as zf:
            members = zf.infolist()
            _check_archive(archive, members)
            written = []
            for info in members:
                parts = _member_parts(archive, info.filename)
                if _is_notebook_member(info, parts):
                    target = into.joinpath(*parts)
                    _copy_member(zf, info, target, archive)
                    written.append(target)
            return written
    except zipfile.BadZipFile as error:
        raise SubmissionPathError(
            f"{archive} is not a readable zip archive ({error}); expected an LMS download"
        ) from None
    except (RuntimeError, NotImplementedError, OSError) as error:
        # an encrypted member, an unknown compression, a file where a folder should be
        raise SubmissionPathError(f"{archive} cannot be extracted: {error}") from None


def _check_archive(archive: Path, members: list[zipfile.ZipInfo]) -> None:
    if len(members) > MAX_ARCHIVE_MEMBERS:
        raise SubmissionPathError(f"{archive} has {len(members)} members, more than the {MAX_ARCHIVE_MEMBERS} allowed")
    total = sum(info.file_size for info in members)
    if total > MAX_ARCHIVE_BYTES:
        raise SubmissionPathError(
            f"{archive} would unpack to {total / 2**20:.0f} MB, more than the {MAX_ARCHIVE_BYTES // 2**20} MB allowed"
        )
    for info in members:
        _member_parts(archive, info.filename)
        if stat.S_ISLNK(info.external_attr >> 16):
            raise SubmissionPathError(f"{archive} contains a symbolic link, {info.filename}; refusing the archive")


def _is_notebook_member(info: zipfile.ZipInfo, parts: tuple[str, ...]) -> bool:
    """A notebook file, outside hidden folders and __MACOSX."""
    return not info.is_dir() and bool(parts) and parts[-1].lower().endswith(".ipynb") and not any(map(skipped, parts))


def _member_parts(archive: Path, name: str) -> tuple[str, ...]:
    """The path components of a member (none for an entry like `./`), refusing absolute
    paths and `..`. Backslashes count as separators, as they do on Windows."""
    posix = name.replace("\\", "/")
    if posix.startswith("/") or re.match(r"^[A-Za-z]:", posix):
        raise SubmissionPathError(f"{archive} contains an absolute path, {name}; refusing the archive")
    parts = tuple(part for part in posix.split("/") if part not in ("", "."))
    if ".." in parts:
        raise SubmissionPathError(
            f"{archive} contains a path that leaves the archive's folder, {name}; refusing the archive"
        )
    return parts


def _copy_member(zf: zipfile.ZipFile, info: zipfile.ZipInfo, target: Path, archive: Path) -> None:
    """Copy one member to `target`, which must not exist yet (a name seen twice)."""
    target.parent.mkdir(parents=True, exist_ok=True)
    try:
        out = open(target, "xb")
    except FileExistsError:
        raise SubmissionPathError(f"{archive} contains {info.filename} twice; refusing the archive") from None
    with out, zf.open(info) as member:
        shutil.copyfileobj(member, out)
