"""Which notebook in a folder of submissions is whose, decided from the top level only.

A folder of submissions (one given by the instructor, or a zip extracted) has a top level
that the instructor's tool made: nbgrader, an LMS's "download all", or the instructor.
Everything below one entry of that top level is one student's own, and the rules here
make sure it stays so:

* the layout is read from the top level alone: nbgrader's when the folder is named
  `submitted`, or is a course folder (it holds `submitted/` and nbgrader's gradebook or
  configuration, or nothing but nbgrader's own folders); else every top-level entry is
  one student's submission. No folder inside a student's submission can change that;
* the id is the top-level entry's (`submission_ids.id_of_entry`), never a name inside;
* a student's submission is one notebook: a folder holding none, or several, is not
  graded, and says so; so are symbolic links (which could point at any file the grader
  can read, the solution included) and hard links (another name of a file elsewhere).

Each entry found becomes a `Found`: a notebook to grade, or the reason it is not graded.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from .submission_ids import id_from_lms_name, id_of_entry, sanitise_id

#: Folders that are never searched: editor and OS debris, not submissions.
SKIPPED_NAMES = ("__MACOSX",)
#: The folders nbgrader (and this grader) keep in a course folder beside submitted/.
COURSE_FOLDERS = frozenset({"source", "release", "submitted", "autograded", "feedback", "exports", "reports"})
#: Files that only nbgrader puts in a course folder.
COURSE_FILES = ("gradebook.db", "nbgrader_config.py")

ONE_NOTEBOOK = "keep one notebook in it and grade again"
NOT_A_NOTEBOOK = "not a notebook (.ipynb)"


@dataclass(frozen=True)
class Found:
    """A submission found: its notebook, or (notebook None) why it is not graded.

    origin: where it is, for messages (a path, or `archive.zip:member`).
    student_id: whose it is; None when its name says nobody's (never with a notebook).
    found_in: the folder given (or the extraction folder), set by submissions.collect.
    """

    origin: str
    student_id: str | None
    notebook: Path | None = None
    reason: str = ""
    found_in: Path | None = None


@dataclass(frozen=True)
class Tree:
    """A folder of submissions, and how paths under it are named in messages."""

    root: Path
    prefix: str  # `<root>/` for a folder, `<archive>:` for an extracted zip

    def origin(self, path: Path) -> str:
        return self.prefix + path.relative_to(self.root).as_posix()


# --- the top level ----------------------------------------------------------------


def from_tree(tree: Tree, assignment: str, *, is_archive: bool = False) -> list[Found]:
    """Every submission of `assignment` under `tree.root`, by the layout of its top level.

    is_archive: the root is an extraction folder, whose own name means nothing.
    """
    root = tree.root
    if not is_archive and root.name == "submitted":
        return from_submitted(tree, root, assignment)
    submitted = course_submitted(root)
    if submitted is not None:
        return from_submitted(tree, submitted, assignment)
    found = []
    for entry in entries(root):
        found += _from_entry(tree, entry, assignment)
    # A student's file that is not a notebook is worth a line only when it is all they
    # handed in (Moodle adds an onlinetext file beside each notebook, for one).
    ids_with_more = {item.student_id for item in found if item.reason != NOT_A_NOTEBOOK}
    return [item for item in found if item.reason != NOT_A_NOTEBOOK or item.student_id not in ids_with_more]


def course_submitted(folder: Path) -> Path | None:
    """`folder/submitted` if `folder` is an nbgrader course folder, else None: one that
    holds nbgrader's own files (`COURSE_FILES`), or whose other folders all have
    nbgrader's names; so a student's folder named `submitted` beside others' folders is
    a student's. Its submitted/ may be a link: the course folder is the instructor's."""
    submitted = folder / "submitted"
    if not submitted.is_dir():
        return None
    if any((folder / name).is_file() for name in COURSE_FILES):
        return submitted
    if any(
        entry.is_dir() and entry.name not in COURSE_FOLDERS or entry.suffix.lower() == ".ipynb"
        for entry in entries(folder)
    ):
        return None
    return submitted


def entries(folder: Path) -> list[Path]:
    """The entries of `folder`, sorted, without hidden ones and __MACOSX."""
    return sorted(entry for entry in folder.iterdir() if not skipped(entry.name))


def skipped(name: str) -> bool:
    return name.startswith(".") or name in SKIPPED_NAMES


def _from_entry(tree: Tree, entry: Path, assignment: str) -> list[Found]:
    """One student's top-level entry: a notebook, or a folder holding one. Files that
    are not notebooks are left out quietly unless an LMS named them (a student who
    handed in the wrong kind of file) or they are zips (never opened here)."""
    origin = tree.origin(entry)
    student_id = id_of_entry(entry.name, is_folder=entry.is_dir(), assignment=assignment)
    if entry.is_symlink():
        return [Found(origin, student_id, reason=symlink_reason(entry))]
    if entry.is_dir():
        return [_one_notebook_under(tree, entry, student_id)]
    suffix = entry.suffix.lower()
    if suffix == ".ipynb":
        return [notebook_found(entry, origin, student_id)]
    if suffix == ".zip":
        return [
            Found(
                origin,
                student_id,
                reason="a zip inside a folder of submissions is not opened: give the zip itself as a path",
            )
        ]
    if id_from_lms_name(entry.name):
        return [Found(origin, student_id, reason=NOT_A_NOTEBOOK)]
    return []


def _one_notebook_under(tree: Tree, folder: Path, student_id: str | None) -> Found:
    """The one notebook somewhere under one student's `folder`, or why there is none."""
    origin = tree.origin(folder)
    notebooks, links, zips = [], [], []
    for parent, subfolders, files in os.walk(folder):  # never into a linked folder
        subfolders[:] = sorted(name for name in subfolders if not skipped(name))
        links += [Path(parent) / name for name in subfolders if (Path(parent) / name).is_symlink()]
        for path in (Path(parent) / name for name in sorted(files) if not skipped(name)):
            if path.suffix.lower() == ".ipynb":
                (links if path.is_symlink() else notebooks).append(path)
            elif path.suffix.lower() == ".zip":
                zips.append(path)
    if links:
        return Found(origin, student_id, reason=symlink_reason(links[0]))
    if len(notebooks) > 1:
        names = ", ".join(path.relative_to(folder).as_posix() for path in notebooks)
        return Found(
            origin,
            student_id,
            reason=f"several notebooks ({names}); {ONE_NOTEBOOK} "
            "(a folder of a whole class is given as the path itself)",
        )
    if not notebooks:
        hint = "; a zip inside a submission is not opened" if zips else ""
        return Found(origin, student_id, reason=f"it holds no notebook (.ipynb){hint}")
    return notebook_found(notebooks[0], tree.origin(notebooks[0]), student_id)


def notebook_found(notebook: Path, origin: str, student_id: str | None) -> Found:
    """A notebook file to grade, unless it is a link (symbolic or hard) to a file elsewhere."""
    if notebook.is_symlink():
        return Found(origin, student_id, reason=symlink_reason(notebook))
    if notebook.stat().st_nlink > 1:
        return Found(
            origin,
            student_id,
            reason="the notebook is a hard link (one more name of a file elsewhere); submit a copy of the file itself",
        )
    if student_id is None:
        return Found(
            origin,
            None,
            reason="its name says whose it is not: name it <student_id>.ipynb, put it "
            "in a folder named after the student, or give the notebook on its "
            "own with the student's id (--student)",
        )
    return Found(origin, student_id, notebook=notebook)


def symlink_reason(path: Path) -> str:
    return (
        f"{path.name} is a symbolic link, which could point at any file on the grader's machine; "
        "links are not followed: submit the file itself"
    )


# --- nbgrader's layout ------------------------------------------------------------


def from_submitted(tree: Tree, submitted: Path, assignment: str) -> list[Found]:
    """One submission for every `<id>/<assignment>/` folder of nbgrader's `submitted`; a
    student who submitted only other assignments (or an empty folder) has none."""
    found = []
    for student_folder in entries(submitted):
        folder = student_folder / assignment
        student_id = sanitise_id(student_folder.name) or None
        if student_folder.is_symlink() or folder.is_symlink():
            link = student_folder if student_folder.is_symlink() else folder
            found.append(Found(tree.origin(link), student_id, reason=symlink_reason(link)))
        elif folder.is_dir():
            found += student_notebook(tree, folder, assignment, student_id)
    return found


def student_notebook(tree: Tree, folder: Path, assignment: str, student_id: str | None) -> list[Found]:
    """The notebook in one student's nbgrader folder `<id>/<assignment>/`:
    `<assignment>.ipynb`, or else the only notebook there (a student who renamed it);
    several others are not graded. Empty when the folder holds no notebook."""
    expected = folder / f"{assignment}.ipynb"
    candidates = [
        path for path in entries(folder) if path.suffix.lower() == ".ipynb" and (path.is_symlink() or path.is_file())
    ]
    if expected in candidates:
        candidates = [expected]
    if len(candidates) > 1:
        names = ", ".join(path.name for path in candidates)
        return [
            Found(
                tree.origin(folder),
                student_id,
                reason=f"several notebooks and none is {expected.name}: {names}; {ONE_NOTEBOOK}",
            )
        ]
    return [notebook_found(path, tree.origin(path), student_id) for path in candidates]
