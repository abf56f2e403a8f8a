"""Finding the submissions to grade: who handed in which notebook.

The grader takes submissions in the forms an instructor actually has:

* nothing at all: nbgrader's own layout, `<course>/submitted/<student_id>/<assignment>/`
  holding `<assignment>.ipynb` (what `nbgrader collect` and `zip_collect` produce);
* a notebook, `alice.ipynb` or an LMS-named file;
* a folder of notebooks, searched recursively; a folder in nbgrader's layout (a
  `submitted/` folder, a course folder holding one, or one student's
  `submitted/<id>/<assignment>/`) is recognised as such;
* a zip as an LMS "download all submissions" gives it.

A notebook's student id comes from its path inside the folder or zip, by the first of
these rules that matches:

1. nbgrader's layout: `.../<id>/<assignment>/<file>.ipynb` -> `<id>`; in a folder laid
   out like `submitted/`, other assignments' folders are ignored.
2. Canvas names each file `<lastfirst>[_late]_<userid>_<submissionid>_<original name>`:
   `doejane_12345_67890_ps1_mdp_review.ipynb` -> `doejane_12345`. The Canvas user id makes
   the id unique; the name keeps it readable in a CSV.
3. Moodle names each folder (or, without "download in folders", each file)
   `<Full Name>_<participantid>_assignsubmission_file_[<original name>]`:
   `Jane Doe_12345_assignsubmission_file_/ps1.ipynb` -> `Jane_Doe_12345`.
4. Any other folder: `<id>/<anything>.ipynb` -> `<id>` (the outermost folder).
5. A plain file: `<id>.ipynb` -> `<id>`, with the assignment's name removed, so
   `alice_ps1_mdp_review.ipynb` -> `alice`.

A notebook given on its own takes the id given as `student`; otherwise `student` keeps
only that student's submission (a folder or zip never renames anyone). Every id is
sanitised to the characters [A-Za-z0-9_.-] (accents dropped, other characters turned
into `_`), since it becomes a folder name and a gradebook key. Two notebooks with the
same id (compared case-insensitively, as a macOS or Windows disk would) are an error
that names both: which one is the real submission is the instructor's call, not the
grader's.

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
import unicodedata
import zipfile
from contextlib import contextmanager
from dataclasses import dataclass, replace
from pathlib import Path, PurePosixPath
from typing import Iterator, Sequence

from .config import COURSE_DIR

#: The most bytes a zip may hold once uncompressed: a class's notebooks are a few MB each.
MAX_ARCHIVE_BYTES = 200 * 1024 * 1024
#: The most members (files and folders) a zip may hold.
MAX_ARCHIVE_MEMBERS = 10_000

#: Folders that are never searched: editor and OS debris, not submissions.
SKIPPED_NAMES = ("__MACOSX",)

CANVAS_NAME = re.compile(r"^(?P<name>[^_]+?)(?:_late)?_(?P<user>\d+)_(?P<submission>\d+)_(?P<rest>.+)$", re.IGNORECASE)
MOODLE_NAME = re.compile(r"^(?P<name>.+?)_(?P<user>\d+)_assignsubmission_[a-z]+_(?P<rest>.*)$", re.IGNORECASE)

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
class _Found:
    """A notebook found on the way, with the id its name gives (None when it gives none)."""

    notebook: Path
    origin: str
    student_id: str | None
    found_in: Path | None = None  # set by collect(), for Submission.found_in


# --- the two entry points ---------------------------------------------------------

@contextmanager
def open_submissions(
    assignment: str,
    paths: Sequence[Path] = (),
    *,
    student: str | None = None,
    course_dir: Path = COURSE_DIR,
) -> Iterator[list[Submission]]:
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
) -> list[Submission]:
    """Every submission of `assignment` in `paths`, or in nbgrader's `submitted/` folder
    of `course_dir` when `paths` is empty; sorted by student id.

    student: the student whose submission to keep; a notebook given on its own (the
        only path) is taken to be theirs, whatever its name.
    workdir: where zips are extracted; the caller owns it (use `open_submissions` to
        have a temporary one). Without it a zip is an error, so that no extraction is
        left behind unnoticed.
    Raises SubmissionPathError for a path that holds no submission, or for two
    notebooks of the same student.
    """
    if student is not None:
        _check_student_id(student)
    if paths:
        found = [replace(item, found_in=_found_in(Path(path), workdir))
                 for path in paths for item in _from_path(Path(path), assignment, workdir)]
        if student is not None and len(paths) == 1 and Path(paths[0]).suffix.lower() == ".ipynb":
            found = [replace(found[0], student_id=student)]  # a notebook on its own: it is theirs
    else:
        found = [replace(item, found_in=course_dir / "submitted")
                 for item in _from_course(course_dir, assignment, student)]
    submissions = _name_students(found, student)
    _check_unique(submissions)
    return sorted(submissions, key=lambda s: s.student_id)


# --- student ids ------------------------------------------------------------------

def sanitise_id(raw: str) -> str:
    """`raw` reduced to [A-Za-z0-9_.-]: accents dropped (José -> Jose), every run of other
    characters turned into one `_`, and no leading or trailing `._-` (so never `..`)."""
    ascii_only = unicodedata.normalize("NFKD", raw).encode("ascii", "ignore").decode("ascii")
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", ascii_only).strip("._-")


def _check_student_id(student: str) -> None:
    if not student or sanitise_id(student) != student:
        raise ValueError(
            f"{student!r} is not a valid student id: use letters, digits and _ . - "
            f"(for example {sanitise_id(student) or 'student_1'!r})"
        )


def id_from_parts(parts: Sequence[str], assignment: str) -> str | None:
    """The student id the rules in the module docstring give a notebook at `parts`
    (folders, then the file name) inside a submissions folder or zip; None if none does."""
    *folders, filename = parts
    for i in range(len(folders) - 1, 0, -1):
        if folders[i] == assignment:
            return sanitise_id(folders[i - 1]) or None
    lms = _id_from_lms_name(filename)
    if lms:
        return lms
    for folder in reversed(folders):
        lms = _id_from_lms_name(folder)
        if lms:
            return lms
    if folders:
        return sanitise_id(folders[0]) or None
    return _id_from_plain_name(Path(filename).stem, assignment)


def _id_from_lms_name(name: str) -> str | None:
    """`name_userid` from a Canvas file name or a Moodle file or folder name, else None."""
    match = MOODLE_NAME.match(name) or CANVAS_NAME.match(name)
    if match is None:
        return None
    return sanitise_id(f"{match['name']}_{match['user']}") or None


def _id_from_plain_name(stem: str, assignment: str) -> str | None:
    """`alice_ps1_mdp_review` -> `alice`; None for a stem that is only the assignment's name."""
    without = re.sub(re.escape(assignment), "", stem, flags=re.IGNORECASE)
    return sanitise_id(without) or None


def _found_in(path: Path, workdir: Path | None) -> Path:
    """The folder that the submissions found at `path` are in (see Submission.found_in)."""
    if path.is_dir():
        return path
    return workdir if path.suffix.lower() == ".zip" and workdir is not None else path.parent


def _name_students(found: list[_Found], student: str | None) -> list[Submission]:
    """Keep `student`'s notebooks only, if a student is given; otherwise every notebook
    must have an id."""
    if student is not None:
        kept = [Submission(student, item.notebook, item.origin, item.found_in)
                for item in found if item.student_id == student]
        if not kept:
            ids = ", ".join(sorted({item.student_id for item in found if item.student_id})) or "none"
            raise SubmissionPathError(f"no submission of student {student!r} among these; found: {ids}")
        return kept
    unnamed = [item.origin for item in found if item.student_id is None]
    if unnamed:
        raise SubmissionPathError(
            f"cannot tell whose notebook {unnamed[0]} is: name it <student_id>.ipynb, put it in a folder "
            "named after the student, or give the notebook on its own with the student's id (--student)"
        )
    return [Submission(item.student_id, item.notebook, item.origin, item.found_in) for item in found]


def _check_unique(submissions: list[Submission]) -> None:
    """Refuse two notebooks of one student: grading either silently would be a guess."""
    seen: dict[str, Submission] = {}
    for submission in submissions:
        key = submission.student_id.casefold()
        if key in seen:
            first = seen[key]
            raise SubmissionPathError(
                f"two notebooks for student {submission.student_id!r}: {first.origin} and {submission.origin}; "
                "keep one (for a resubmission, the latest) and grade again"
            )
        seen[key] = submission


# --- paths ------------------------------------------------------------------------

def _from_path(path: Path, assignment: str, workdir: Path | None) -> list[_Found]:
    if not path.exists():
        raise SubmissionPathError(f"{path} does not exist; {EXPECTED}")
    if path.is_dir():
        return _from_folder(path, assignment)
    suffix = path.suffix.lower()
    if suffix == ".ipynb":
        return [_Found(path, str(path), id_from_parts([path.name], assignment))]
    if suffix == ".zip":
        return _from_zip(path, assignment, workdir)
    raise SubmissionPathError(f"{path} is neither a notebook, a folder nor a zip; {EXPECTED}")


def _from_folder(folder: Path, assignment: str) -> list[_Found]:
    """The notebooks of a folder: one student's nbgrader folder `<id>/<assignment>/`
    (recognised by its `<assignment>.ipynb`), or a folder of many."""
    if folder.name == assignment and (folder / f"{assignment}.ipynb").is_file():
        notebook = folder / f"{assignment}.ipynb"
        return [_Found(notebook, str(notebook), sanitise_id(folder.resolve().parent.name) or None)]
    return _from_root(folder, assignment, origin_prefix=f"{folder}{os.sep}")


def _from_root(root: Path, assignment: str, *, origin_prefix: str) -> list[_Found]:
    """The notebooks under a folder or an extracted zip: in nbgrader's layout if `root`
    (or its `submitted/`) is laid out like nbgrader's submitted/, else by the LMS rules."""
    for submitted in (root, root / "submitted"):
        if _is_submitted_folder(submitted, assignment):
            found = _from_submitted(submitted, assignment)
            if not found:
                raise SubmissionPathError(
                    f"{submitted} holds no notebooks of {assignment} in <student_id>/{assignment}/"
                )
            return [_Found(f.notebook, origin_prefix + f.notebook.relative_to(root).as_posix(), f.student_id)
                    for f in found]
    return _from_tree(root, assignment, origin_prefix=origin_prefix)


def _from_tree(root: Path, assignment: str, *, origin_prefix: str) -> list[_Found]:
    """Every notebook under `root`, named by `id_from_parts`."""
    notebooks = _notebooks_under(root)
    if not notebooks:
        raise SubmissionPathError(f"{root} holds no notebooks (.ipynb files); {EXPECTED}")
    found = []
    for notebook in notebooks:
        parts = notebook.relative_to(root).parts
        origin = origin_prefix + PurePosixPath(*parts).as_posix()
        found.append(_Found(notebook, origin, id_from_parts(parts, assignment)))
    return found


def _notebooks_under(root: Path) -> list[Path]:
    """The .ipynb files under `root`, without following symbolic links to folders and
    without hidden entries (.ipynb_checkpoints, ._ files) or __MACOSX."""
    notebooks = []
    for folder, subfolders, files in os.walk(root):
        subfolders[:] = sorted(name for name in subfolders if not _skipped(name))
        notebooks += [Path(folder) / name for name in sorted(files)
                      if name.lower().endswith(".ipynb") and not _skipped(name)]
    return notebooks


def _skipped(name: str) -> bool:
    return name.startswith(".") or name in SKIPPED_NAMES


# --- nbgrader's layout ------------------------------------------------------------

def _from_course(course_dir: Path, assignment: str, student: str | None) -> list[_Found]:
    """nbgrader's `<course>/submitted/`, or only `student`'s folder in it."""
    submitted = course_dir / "submitted"
    layout = f"{submitted}{os.sep}<student_id>{os.sep}{assignment}{os.sep}{assignment}.ipynb"
    if not submitted.is_dir():
        raise SubmissionPathError(
            f"there is no nbgrader submissions folder {submitted}; expected {layout} "
            "(run `nbgrader collect` or `nbgrader zip_collect`), or give notebooks, folders or an LMS zip"
        )
    if student is not None:
        folder = submitted / student / assignment
        notebook = _student_notebook(folder, assignment) if folder.is_dir() else None
        if notebook is None:
            raise SubmissionPathError(f"student {student!r} has no submission of {assignment}; expected {layout}")
        return [_Found(notebook, str(notebook), student)]
    found = _from_submitted(submitted, assignment)
    if not found:
        raise SubmissionPathError(f"no submissions of {assignment} in {submitted}; expected {layout}")
    return found


def _is_submitted_folder(folder: Path, assignment: str) -> bool:
    """Whether `folder` is laid out like nbgrader's submitted/: <id>/<assignment>/."""
    return folder.is_dir() and any(
        (child / assignment).is_dir() for child in folder.iterdir() if child.is_dir() and not _skipped(child.name)
    )


def _from_submitted(submitted: Path, assignment: str) -> list[_Found]:
    """One notebook for every `<id>/<assignment>/` folder; a student who submitted only
    other assignments (or an empty folder) has none, and is left out."""
    found = []
    for student_folder in sorted(submitted.iterdir()):
        folder = student_folder / assignment
        if _skipped(student_folder.name) or not folder.is_dir():
            continue
        notebook = _student_notebook(folder, assignment)
        if notebook is not None:
            found.append(_Found(notebook, str(notebook), sanitise_id(student_folder.name) or None))
    return found


def _student_notebook(folder: Path, assignment: str) -> Path | None:
    """The notebook in one student's assignment folder: `<assignment>.ipynb`, or else the
    only notebook there (a student who renamed it); several others are an error."""
    expected = folder / f"{assignment}.ipynb"
    if expected.is_file():
        return expected
    candidates = sorted(p for p in folder.glob("*.ipynb") if p.is_file() and not _skipped(p.name))
    if len(candidates) > 1:
        names = ", ".join(p.name for p in candidates)
        raise SubmissionPathError(f"{folder} holds several notebooks and none is {expected.name}: {names}")
    return candidates[0] if candidates else None


# --- zips -------------------------------------------------------------------------

def _from_zip(archive: Path, assignment: str, workdir: Path | None) -> list[_Found]:
    if workdir is None:
        raise SubmissionPathError(
            f"{archive} is a zip: extract it with open_submissions(), or give collect() a workdir to extract into"
        )
    into = Path(tempfile.mkdtemp(prefix="zip-", dir=workdir))
    if not extract_notebooks(archive, into):
        raise SubmissionPathError(f"{archive} holds no notebooks (.ipynb files); expected an LMS download of notebooks")
    return _from_root(into, assignment, origin_prefix=f"{archive}:")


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
    return not info.is_dir() and bool(parts) and parts[-1].lower().endswith(".ipynb") and not any(map(_skipped, parts))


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
