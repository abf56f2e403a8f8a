"""Student ids from the names an instructor's tool gives submissions.

A submission's id comes from one name only: the top-level entry (a file or a folder)
that nbgrader, an LMS or the instructor made for that student. Names further down are
the student's own choice, so they never name anyone (see submissions.py).

The rules, applied to that one name:

1. Canvas names each file `<lastfirst>[_late]_<userid>_<submissionid>_<original name>`:
   `doejane_12345_67890_ps1_mdp_review.ipynb` -> `doejane_12345`. The Canvas user id makes
   the id unique; the name keeps it readable in a CSV.
2. Moodle names each folder (or, without "download in folders", each file)
   `<Full Name>_<participantid>_assignsubmission_file_[<original name>]`:
   `Jane Doe_12345_assignsubmission_file_/` -> `Jane_Doe_12345`.
3. Any other folder is named after its student: `alice/` -> `alice`.
4. Any other file: `<id>.ipynb` -> `<id>`, with the assignment's name removed, so
   `alice_ps1_mdp_review.ipynb` -> `alice`.

Every id is sanitised to the characters [A-Za-z0-9_.-] (accents dropped, other
characters turned into `_`), since it becomes a folder name and a gradebook key.
"""

from __future__ import annotations

import re
import unicodedata
from pathlib import PurePosixPath
from typing import Sequence

CANVAS_NAME = re.compile(r"^(?P<name>[^_]+?)(?:_late)?_(?P<user>\d+)_(?P<submission>\d+)_(?P<rest>.+)$", re.IGNORECASE)
MOODLE_NAME = re.compile(r"^(?P<name>.+?)_(?P<user>\d+)_assignsubmission_[a-z]+_(?P<rest>.*)$", re.IGNORECASE)


def sanitise_id(raw: str) -> str:
    """`raw` reduced to [A-Za-z0-9_.-]: accents dropped (José -> Jose), every run of other
    characters turned into one `_`, and no leading or trailing `._-` (so never `..`)."""
    ascii_only = unicodedata.normalize("NFKD", raw).encode("ascii", "ignore").decode("ascii")
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", ascii_only).strip("._-")


def check_student_id(student: str) -> None:
    """Raise ValueError, suggesting a valid id, unless `student` is already one."""
    if not student or sanitise_id(student) != student:
        raise ValueError(
            f"{student!r} is not a valid student id: use letters, digits and _ . - "
            f"(for example {sanitise_id(student) or 'student_1'!r})"
        )


def id_of_entry(name: str, *, is_folder: bool, assignment: str) -> str | None:
    """The student id of a top-level entry called `name` (rules 1-4 of the module
    docstring); None when the name gives none (a file named only after the assignment)."""
    lms = id_from_lms_name(name)
    if lms:
        return lms
    if is_folder:
        return sanitise_id(name) or None
    return id_from_plain_name(PurePosixPath(name).stem, assignment)


def id_from_parts(parts: Sequence[str], assignment: str) -> str | None:
    """The id of a notebook at `parts` (folders, then the file name) inside a folder of
    submissions: the id of its top-level entry, `parts[0]`, whatever lies below it."""
    return id_of_entry(parts[0], is_folder=len(parts) > 1, assignment=assignment)


def id_from_lms_name(name: str) -> str | None:
    """`name_userid` from a Canvas file name or a Moodle file or folder name, else None.

    When both patterns match, the one whose prefix ends first wins: the LMS writes its
    prefix before the student's own file name, so a student who names a file like
    another LMS's entry (`Vic Tim_123_assignsubmission_file_.ipynb`) only lengthens
    the part the rules ignore.
    """
    matches = [match for match in (CANVAS_NAME.match(name), MOODLE_NAME.match(name)) if match is not None]
    if not matches:
        return None
    first = min(matches, key=lambda match: match.start("rest"))
    return sanitise_id(f"{first['name']}_{first['user']}") or None


def id_from_plain_name(stem: str, assignment: str) -> str | None:
    """`alice_ps1_mdp_review` -> `alice`; None for a stem that is only the assignment's name."""
    without = re.sub(re.escape(assignment), "", stem, flags=re.IGNORECASE)
    return sanitise_id(without) or None
