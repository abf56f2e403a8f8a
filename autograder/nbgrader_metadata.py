"""What nbgrader's metadata makes of a notebook cell: its grade_id and its kind.

The kind is decided by nbgrader's own predicates (`is_solution`, `is_grade`, `is_locked`
of `nbgrader.utils`). A submitted notebook is untrusted, and its metadata may be malformed
(a list where a dict belongs, a grade_id that is not a string): a cell whose nbgrader
metadata is not a dict with a non-empty string grade_id counts as a cell without nbgrader
metadata, and only a cell that passes this check is shown to nbgrader's predicates.
Cells are nbformat's notebook nodes (as `nbformat.read` gives them).
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

KINDS = ("given", "answer", "test", "markdown", "other")


def _nbgrader_utils() -> ModuleType:
    """nbgrader's module `nbgrader.utils`, whose predicates say what a cell is.

    Importing it as `nbgrader.utils` first runs nbgrader/__init__.py, which loads nbgrader's
    server extensions, its gradebook's database layer and nbconvert; the grader reads the
    source notebook before its first submission goes out, and the in-kernel hidden tests
    read it in every student's kernel, and neither should wait for those. Unless nbgrader is
    loaded already, its utils.py runs on its own, from nbgrader's installed package (it
    imports nothing of nbgrader).
    """
    if "nbgrader.utils" in sys.modules:
        return sys.modules["nbgrader.utils"]
    package = importlib.util.find_spec("nbgrader")
    spec = importlib.util.spec_from_file_location("_nbgrader_utils", Path(package.origin).with_name("utils.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


_utils = _nbgrader_utils()


def grade_id_of(cell) -> str | None:
    """The cell's grade_id, or None for a cell without usable nbgrader metadata (none, or not
    a dict with a non-empty string grade_id)."""
    metadata = cell.get("metadata")
    meta = metadata.get("nbgrader") if isinstance(metadata, dict) else None
    if not isinstance(meta, dict):
        return None
    value = meta.get("grade_id")
    return value if isinstance(value, str) and value else None


def kind_of(cell) -> str:
    """One of KINDS: "markdown"; for a code cell with usable nbgrader metadata, "answer" (a
    solution cell), "test" (a grade cell), "given" (a locked cell) or "other"; "other" for
    every other cell (a code cell without nbgrader metadata, a raw cell)."""
    if cell.cell_type == "markdown":
        return "markdown"
    if cell.cell_type != "code" or grade_id_of(cell) is None:
        return "other"
    if _utils.is_solution(cell):
        return "answer"
    if _utils.is_grade(cell):
        return "test"
    if _utils.is_locked(cell):
        return "given"
    return "other"


def points_of(cell) -> float:
    """The points of a grade cell (0 if it states none); ValueError if they are not a number."""
    value = cell.metadata["nbgrader"].get("points", 0)
    try:
        return float(value)
    except (TypeError, ValueError):
        raise ValueError(f"test cell {grade_id_of(cell)!r} has points {value!r}, which is not a number") from None
