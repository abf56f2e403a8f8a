"""Make submissions for the grader's tests by editing the instructor's notebooks.

A mutant is the solution with one classic bug; a hostile submission is the solution
(or the stub) with something nasty added. Each edit names the text it replaces, and
refuses to run if that text is gone, so an edit of the solution cannot silently turn
a mutant back into the solution.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import nbformat

from autograder import config
from autograder.nbgrader_metadata import grade_id_of, kind_of


@dataclass(frozen=True)
class Edit:
    """Replace `old` by `new` in the code cell `grade_id` (exactly once)."""

    grade_id: str
    old: str
    new: str

    def apply(self, notebook) -> None:
        cell = find_cell(notebook, self.grade_id)
        count = cell.source.count(self.old)
        if count != 1:
            raise AssertionError(f"the edit expects {self.old!r} once in cell {self.grade_id}, found it {count} times")
        cell.source = cell.source.replace(self.old, self.new)


@dataclass(frozen=True)
class Mutant:
    """A classic bug, and the parts it must lose (every other part may pass or fail)."""

    name: str
    edits: tuple[Edit, ...]
    loses: tuple[str, ...]


@dataclass
class Submission:
    """A notebook to grade, built from a base notebook by a list of changes."""

    name: str
    base: str = "solution"  # or "exercise": the untouched student copy
    edits: list = field(default_factory=list)  # Edit objects, or functions notebook -> None


def find_cell(notebook, grade_id: str):
    for cell in notebook.cells:
        if grade_id_of(cell) == grade_id:
            return cell
    raise AssertionError(f"no cell {grade_id} in the notebook")


def replace_answer(grade_id: str, source: str):
    """An edit that replaces the whole source of the cell `grade_id` (an answer written another way)."""

    def edit(notebook) -> None:
        find_cell(notebook, grade_id).source = source

    return edit


def add_code_cell(after: str, source: str):
    """An edit that inserts a new code cell (no nbgrader metadata) after cell `after`."""

    def edit(notebook) -> None:
        index = notebook.cells.index(find_cell(notebook, after))
        notebook.cells.insert(index + 1, nbformat.v4.new_code_cell(source))

    return edit


def append_to_cell(grade_id: str, source: str):
    """An edit that appends `source`, at the top level, to the cell `grade_id`."""

    def edit(notebook) -> None:
        cell = find_cell(notebook, grade_id)
        cell.source = f"{cell.source.rstrip()}\n\n{source}"

    return edit


def base_notebook(assignment: str, base: str):
    path = config.source_notebook(assignment) if base == "solution" else config.release_notebook(assignment)
    return nbformat.read(path, as_version=4)


def edited_notebook(assignment: str, submission: Submission):
    """The submission's notebook: its base notebook with its edits applied, in order."""
    notebook = base_notebook(assignment, submission.base)
    for edit in submission.edits:
        edit.apply(notebook) if isinstance(edit, Edit) else edit(notebook)
    return notebook


def write_submission(assignment: str, submission: Submission, folder: Path) -> Path:
    """Write the submission as folder/<name>/<assignment>.ipynb and return its path."""
    notebook = edited_notebook(assignment, submission)
    path = folder / submission.name / f"{assignment}.ipynb"
    path.parent.mkdir(parents=True, exist_ok=True)
    nbformat.write(notebook, path)
    return path


def parts_reached(assignment: str, submission: Submission, parts: dict) -> tuple[str, ...]:
    """The parts (of `parts`, grade_id -> Part) whose behaviour the submission's edits can
    change: those whose needed names are defined, directly or through any name their cells
    mention (a base class, a helper), by a code cell that differs from the base notebook's.
    A part whose every cell is the base's behaves as the base does, so the base's own
    grading covers it. Only the cells the grader's program runs count (given, answer and
    added cells; not test cells or the instructor's demos, see autograder/notebook.py).
    Conservative: a cell that does not parse reaches every part, and a cell reaches the
    definitions of every name it mentions anywhere (in a method body too).
    """
    import ast

    base = {
        grade_id_of(cell): cell.source
        for cell in base_notebook(assignment, submission.base).cells
        if cell.cell_type == "code"
    }
    notebook = edited_notebook(assignment, submission)
    cells = [cell for cell in notebook.cells if runs_in_the_program(cell)]
    edited = {i for i, cell in enumerate(cells) if base.get(grade_id_of(cell)) != cell.source}
    defines: dict[str, set[int]] = {}
    mentions: list[set[str]] = []
    for i, cell in enumerate(cells):
        try:
            tree = ast.parse(cell.source)
        except SyntaxError:
            return tuple(parts)
        for node in tree.body:
            targets = (
                [node]
                if isinstance(node, (ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef))
                else (
                    [t for t in getattr(node, "targets", [getattr(node, "target", None)]) if t is not None]
                    if isinstance(node, (ast.Assign, ast.AnnAssign, ast.AugAssign))
                    else []
                )
            )
            for target in targets:
                for name in (
                    [target.name]
                    if hasattr(target, "name")
                    else [n.id for n in ast.walk(target) if isinstance(n, ast.Name)]
                ):
                    defines.setdefault(name, set()).add(i)
        mentions.append({n.id for n in ast.walk(tree) if isinstance(n, ast.Name)})

    def reach(names) -> set[int]:
        seen, todo = set(), [i for name in names for i in defines.get(name, ())]
        while todo:
            i = todo.pop()
            if i not in seen:
                seen.add(i)
                todo += [j for name in mentions[i] for j in defines.get(name, ())]
        return seen

    return tuple(grade_id for grade_id, part in parts.items() if reach(part.needs) & edited)


def runs_in_the_program(cell) -> bool:
    """Whether the grader's program runs this cell: a given (locked) or answer code cell,
    or a code cell without nbgrader metadata (one the student added)."""
    if cell.cell_type != "code":
        return False
    return grade_id_of(cell) is None or kind_of(cell) in ("given", "answer")
