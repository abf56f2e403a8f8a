"""Each instructor notebook runs top to bottom in one namespace, the way a kernel runs
it under plain `nbgrader autograde`: every public test and every in-kernel hidden part
passes for the solution."""

from __future__ import annotations

import nbformat
import pytest

from autograder import config


@pytest.mark.parametrize("assignment", list(config.ASSIGNMENTS))
def test_the_solution_notebook_runs_clean_in_one_kernel(assignment, monkeypatch, tmp_path):
    """Executing every code cell of the source notebook in order raises nothing."""
    monkeypatch.chdir(tmp_path)  # a notebook that writes files writes them here
    notebook = nbformat.read(config.source_notebook(assignment), as_version=4)
    namespace = {"__name__": "__main__"}
    for number, cell in enumerate(notebook.cells, start=1):
        if cell.cell_type != "code":
            continue
        grade_id = cell.metadata.get("nbgrader", {}).get("grade_id", "?")
        try:
            exec(compile(cell.source, f"<{assignment} cell {number} ({grade_id})>", "exec"), namespace)
        except Exception as error:
            pytest.fail(
                f"cell {number} ({grade_id}) of the {assignment} solution raised {type(error).__name__}: {error}"
            )
