"""Scores into nbgrader's gradebook, so that `nbgrader export` and formgrader keep working.

nbgrader's own autograder writes the gradebook in two steps, and this module does both
the way nbgrader does:

* `ensure_assignment` is `nbgrader generate_assignment`'s database half: it runs
  nbgrader's own preprocessors (LockCells, ClearSolutions, ClearOutput,
  CheckCellMetadata, ComputeChecksums, SaveCells) over the instructor's source, so the
  assignment, its notebook, grade cells (max_score = points), solution cells, task cells
  and source cells (the student version of every nbgrader cell, hidden tests kept) are
  exactly the rows generate_assignment would write.
* `record` is `nbgrader autograde`'s: the rows nbgrader's `add_submission` gives a new
  submission (submission, submitted notebook, grade and comment rows), then
  SaveAutoGrades' auto_score on each grade.

`record` differs from nbgrader in one way on purpose: nbgrader commits after every
row, so an interrupt can leave a student half-written. Here everything for one student
(student, submission, submitted notebook, grades, comments) is one transaction: a
student is either fully recorded or untouched, and no other student's rows are ever
written. Scores are only ever auto_score: an instructor's manual_score from formgrader
is kept (nbgrader shows manual_score when it is set) and, as nbgrader does, such a
grade is flagged as needing manual grading so that the instructor reviews it.

formgrader lists these scores as they are; to open one submission it also reads the
notebook in `<course>/autograded/<id>/<assignment>/`, which this module does not write.

Concurrency: every call opens its own connection and closes it (a `Recorder` keeps one
for a run, holding no transaction between students). Writes in one process take a lock
per database, so they never race SQLite's single writer; other processes (formgrader, a
second grader) are waited for with SQLite's busy timeout.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import nbformat
from nbgrader.api import (
    Comment,
    Grade,
    Gradebook,
    MissingEntry,
    Notebook,
    Student,
    SubmittedAssignment,
    SubmittedNotebook,
    new_uuid,
)
from nbgrader.nbgraderformat import ValidationError
from nbgrader.preprocessors import (
    CheckCellMetadata,
    ClearOutput,
    ClearSolutions,
    ComputeChecksums,
    LockCells,
    SaveCells,
)
from sqlalchemy import insert, select, update
from traitlets.config import Config

from .gradebook_db import connect, opened, sqlite_path, with_busy_timeout, writing
from .results import PartResult, StudentResult

#: nbgrader's course id when none is configured (CourseDirectory.course_id).
DEFAULT_COURSE_ID = ""

#: generate_assignment's preprocessors up to SaveCells, in its order. The ones before
#: LockCells (header/footer, autotest instantiation) do not touch nbgrader cells here.
_SAVE_CELLS_PIPELINE = (LockCells, ClearSolutions, ClearOutput, CheckCellMetadata, ComputeChecksums, SaveCells)


class GradebookError(Exception):
    """The gradebook cannot take these scores; the message says why and what to do."""


# --- the assignment -----------------------------------------------------------------


def ensure_assignment(
    assignment: str,
    notebook: str,
    source: Path,
    db_url: str,
    *,
    course_id: str = DEFAULT_COURSE_ID,
    config: Config | None = None,
) -> None:
    """Create or update `assignment` and its notebook `notebook` (the file name without
    .ipynb) from the instructor's `source` notebook, as `nbgrader generate_assignment`
    does; running it again is harmless.

    config: the course's nbgrader configuration, if it changes ClearSolutions' stubs, so
        that source cells and checksums match the released notebook exactly.
    Raises GradebookError if the source adds or removes nbgrader cells while the
    gradebook holds submissions (nbgrader refuses that too: the old grades would no
    longer add up); changed points are fine.
    """
    source = Path(source)
    if not source.is_file():
        raise GradebookError(f"the source notebook {source} does not exist")
    nb = nbformat.read(source, as_version=4)
    resources = {"nbgrader": {"assignment": assignment, "notebook": notebook, "db_url": with_busy_timeout(db_url)}}
    with writing(db_url):
        with opened(db_url, course_id) as gb:
            gb.update_or_create_assignment(assignment)
        try:
            for step in _SAVE_CELLS_PIPELINE:
                nb, resources = step(config=config or Config()).preprocess(nb, resources)
        except (RuntimeError, ValidationError) as error:
            raise GradebookError(f"cannot update {assignment}/{notebook} in the gradebook: {error}") from None


def _has_notebook(db_url: str, course_id: str, assignment: str, notebook: str) -> bool:
    with opened(db_url, course_id) as gb:
        try:
            gb.find_notebook(notebook, assignment)
        except MissingEntry:
            return False
        return True


# --- one student's scores -----------------------------------------------------------


def record(
    result: StudentResult,
    *,
    assignment: str,
    notebook: str,
    source: Path,
    db_url: str,
    course_id: str = DEFAULT_COURSE_ID,
) -> None:
    """Write `result` as the student's autograded scores, in one transaction.

    The student and the submission are created if needed; recording a student again
    replaces their auto scores, so a regrade gives the same rows. Every graded part
    must be a grade cell of the notebook, with the same points. A grade cell that the
    result does not score (or every cell, when the submission could not be graded at
    all, `result.failure`) gets no auto score and is flagged for manual grading, so
    formgrader shows it to the instructor.

    source: the instructor's source notebook; the assignment is created from it if the
        gradebook does not have it yet (see `ensure_assignment`).
    """
    with Recorder(db_url, assignment=assignment, notebook=notebook, source=source, course_id=course_id) as recorder:
        recorder.record(result)


class Recorder:
    """Records many students of one notebook on one connection: `record` for each.

    The gradebook is opened on the first `record` and kept until `close`; each student is
    written as it is graded, in a transaction of its own, with the rows and the guarantees
    of the module's `record` (which is this for one student). The notebook's cells are
    read once; each student's rows are written with plain statements on nbgrader's
    tables, not through its ORM objects (why: autograder/DESIGN.md, "The gradebook's
    Recorder").
    """

    def __init__(
        self, db_url: str, *, assignment: str, notebook: str, source: Path, course_id: str = DEFAULT_COURSE_ID
    ):
        self.db_url = db_url
        self.assignment, self.notebook, self.source, self.course_id = assignment, notebook, source, course_id
        self._gradebook: Gradebook | None = None
        self._cells: _NotebookCells | None = None

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()

    def close(self) -> None:
        if self._gradebook is not None:
            self._gradebook.close()
            self._gradebook = None

    def record(self, result: StudentResult) -> None:
        """Write `result` as the student's autograded scores, in one transaction (see `record`)."""
        with writing(self.db_url):
            if self._gradebook is None:
                if not _has_notebook(self.db_url, self.course_id, self.assignment, self.notebook):
                    ensure_assignment(
                        self.assignment, self.notebook, self.source, self.db_url, course_id=self.course_id
                    )
                self._gradebook = connect(self.db_url, self.course_id)
            gb = self._gradebook
            try:
                if self._cells is None:
                    self._cells = _NotebookCells.of(gb.find_notebook(self.notebook, self.assignment))
                parts = {} if result.failure else result.parts
                _check_parts(parts, self._cells)
                _write_student(gb.db, result.student_id, self._cells, parts)
                gb.db.commit()
            except BaseException:  # KeyboardInterrupt too: nothing of this student is kept,
                gb.db.rollback()  # and the connection holds no lock until the next student
                raise


@dataclass(frozen=True)
class _NotebookCells:
    """The ids that one notebook's submissions refer to, read once from nbgrader's rows."""

    name: str  # assignment/notebook, for messages
    notebook_id: str
    assignment_id: str
    grade_cells: dict[str, tuple[str, float]]  # grade_id -> (cell id, max_score)
    commented: tuple[str, ...]  # solution and task cells: each submission has a comment on each
    task_cells: tuple[str, ...]  # graded by hand only: each submission has a grade row for each

    @classmethod
    def of(cls, nb: Notebook) -> _NotebookCells:
        return cls(
            name=f"{nb.assignment.name}/{nb.name}",
            notebook_id=nb.id,
            assignment_id=nb.assignment.id,
            grade_cells={cell.name: (cell.id, cell.max_score) for cell in nb.grade_cells},
            commented=tuple(cell.id for cell in [*nb.solution_cells, *nb.task_cells]),
            task_cells=tuple(cell.id for cell in nb.task_cells),
        )


def _check_parts(parts: dict[str, PartResult], cells: _NotebookCells) -> None:
    """Refuse scores the gradebook has no cell for, or with other points than the cell,
    before anything is written: nbgrader's totals add up the cells' max_score."""
    unknown = sorted(set(parts) - set(cells.grade_cells))
    if unknown:
        raise GradebookError(
            f"parts {', '.join(unknown)} are not grade cells of {cells.name} "
            f"(its grade cells: {', '.join(sorted(cells.grade_cells)) or 'none'}); "
            "run ensure_assignment with the current source"
        )
    for grade_id, part in parts.items():
        points = cells.grade_cells[grade_id][1]
        if not math.isclose(part.max_score, points):
            raise GradebookError(
                f"part {grade_id} is worth {part.max_score:g} points in the result but "
                f"{points:g} in the gradebook; run ensure_assignment with the current source"
            )


# nbgrader's tables, written with plain statements (see Recorder).
_STUDENTS, _SUBMISSIONS = Student.__table__, SubmittedAssignment.__table__
_SUBMITTED_NOTEBOOKS, _GRADES, _COMMENTS = SubmittedNotebook.__table__, Grade.__table__, Comment.__table__


def _write_student(db, student_id: str, cells: _NotebookCells, parts: dict[str, PartResult]) -> None:
    """Every row of one student's submission of the notebook, in the open session,
    uncommitted: the rows that nbgrader's add_submission creates (submission, submitted
    notebook, a grade row for each grade and task cell, a comment for each solution and
    task cell), made where missing, then each grade cell's auto score."""
    if db.execute(select(_STUDENTS.c.id).where(_STUDENTS.c.id == student_id)).first() is None:
        db.execute(insert(_STUDENTS).values(id=student_id))
    submission, _ = _find_or_add(db, _SUBMISSIONS, assignment_id=cells.assignment_id, student_id=student_id)
    submitted, new = _find_or_add(db, _SUBMITTED_NOTEBOOKS, assignment_id=submission, notebook_id=cells.notebook_id)
    if new:
        for table, cell_ids in ((_COMMENTS, cells.commented), (_GRADES, cells.task_cells)):
            if cell_ids:
                db.execute(
                    insert(table), [{"id": new_uuid(), "notebook_id": submitted, "cell_id": cell} for cell in cell_ids]
                )
    grades = {
        cell: (grade, manual)
        for grade, cell, manual in db.execute(
            select(_GRADES.c.id, _GRADES.c.cell_id, _GRADES.c.manual_score).where(_GRADES.c.notebook_id == submitted)
        )
    }
    for name, (cell, _) in cells.grade_cells.items():
        grade, manual_score = grades.get(cell, (None, None))
        values = _grade_values(parts.get(name), manual_score)
        if grade is None:
            db.execute(insert(_GRADES).values(id=new_uuid(), notebook_id=submitted, cell_id=cell, **values))
        else:
            db.execute(update(_GRADES).where(_GRADES.c.id == grade).values(**values))


def _find_or_add(db, table, **columns) -> tuple[str, bool]:
    """The id of the row of `table` with these `columns`, inserted (with a new id) if
    there is none; and whether it was inserted."""
    found = db.execute(select(table.c.id).filter_by(**columns)).scalar()
    if found is not None:
        return found, False
    found = new_uuid()
    db.execute(insert(table).values(id=found, **columns))
    return found, True


def _grade_values(part: PartResult | None, manual_score: float | None) -> dict:
    """SaveAutoGrades' rule: the auto score, and a manual review flag when there is no
    auto score or an instructor has set a manual score that now overrides it."""
    auto_score = None if part is None else float(part.score)
    return {"auto_score": auto_score, "needs_manual_grade": auto_score is None or manual_score is not None}


# --- reading ------------------------------------------------------------------------


def students(db_url: str, *, course_id: str = DEFAULT_COURSE_ID) -> list[str]:
    """The ids of every student in the gradebook, sorted; [] when there is no gradebook yet
    (without creating one)."""
    path = sqlite_path(db_url)
    if path is not None and not path.exists():
        return []
    with opened(db_url, course_id) as gb:
        return sorted(student.id for student in gb.students)
