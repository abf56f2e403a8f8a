"""Stored notebooks kept clean (autograder/strip_outputs.py): what running adds goes, what the course is stays."""

from __future__ import annotations

import nbformat

from autograder import config
from autograder.strip_outputs import strip_notebook

SOURCE = config.source_notebook("ps1_mdp_review")


def test_strip_notebook_removes_what_running_adds(tmp_path):
    """Outputs, execution counts, timing metadata and language details go; nbgrader metadata stays."""
    nb = nbformat.read(SOURCE, as_version=4)
    for n, cell in enumerate(nb.cells):
        if cell.cell_type == "code":
            cell.execution_count = n
            cell.outputs = [nbformat.v4.new_output("stream", name="stdout", text="hi\n")]
            cell.metadata["execution"] = {"iopub.status.idle": "2026-01-01T00:00:00Z"}
    nb.metadata["language_info"] = {"name": "python", "version": "3.11.7", "mimetype": "text/x-python"}
    path = tmp_path / "run.ipynb"
    nbformat.write(nb, path)
    assert strip_notebook(path) is True
    assert path.read_bytes() == SOURCE.read_bytes()
    assert strip_notebook(path) is False
