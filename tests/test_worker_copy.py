"""Tests of autograder.worker_copy: the worker gets the submission's code, not its outputs.

The unit tests strip small notebooks; one test grades, through a real Grader, the
solution with 20 MB of saved outputs (more than a worker may write in one file).
"""

from __future__ import annotations

import json

import pytest
from ps1_submissions import ASSIGNMENT

from autograder import config, worker_copy
from autograder.worker_copy import stripped_notebook, worker_files

OUTPUT_BYTES = 20 * 1024 * 1024


def notebook_with_outputs(text: str) -> dict:
    return {
        "cells": [
            {"cell_type": "markdown", "metadata": {}, "source": "# hi", "attachments": {"a.png": {"image/png": "x"}}},
            {
                "cell_type": "code",
                "metadata": {"tags": ["t"]},
                "source": "print(1)",
                "execution_count": 7,
                "outputs": [{"output_type": "stream", "name": "stdout", "text": text}],
            },
        ],
        "metadata": {"kernelspec": {"name": "python3"}},
        "nbformat": 4,
        "nbformat_minor": 5,
    }


def test_outputs_are_stripped_and_code_kept():
    """Code cells lose their outputs and execution counts, cells their attachments;
    sources, metadata and the text cells stay as they were (accents included)."""
    original = notebook_with_outputs("é" * 1000)
    stripped = json.loads(stripped_notebook(json.dumps(original).encode()))
    markdown, code = stripped["cells"]
    assert code["outputs"] == [] and code["execution_count"] is None
    assert code["source"] == "print(1)" and code["metadata"] == {"tags": ["t"]}
    assert "attachments" not in markdown and markdown["source"] == "# hi"
    assert stripped["metadata"] == original["metadata"] and stripped["nbformat"] == 4


@pytest.mark.parametrize("data", [b"", b"not json", b"[1, 2]", b'{"cells": 3}', b"\xff\xfe", b"[" * 100_000])
def test_what_is_not_a_notebook_is_left_out(tmp_path, data):
    """Bytes that are not a JSON notebook are not put in the worker (the program built
    from the submission does not need the file)."""
    assert stripped_notebook(data) is None
    path = tmp_path / "alice.ipynb"
    path.write_bytes(data)
    assert worker_files(path) == {}


def test_the_copy_is_bounded(tmp_path, monkeypatch):
    """A notebook whose stripped copy is still past MAX_COPY_BYTES (huge sources) is left
    out; one under it is copied under its own name; no notebook means no files."""
    path = tmp_path / "alice.ipynb"
    path.write_text(json.dumps(notebook_with_outputs("x" * 50_000)))
    assert list(worker_files(path)) == ["alice.ipynb"] and len(worker_files(path)["alice.ipynb"]) < 5_000
    monkeypatch.setattr(worker_copy, "MAX_COPY_BYTES", 100)
    assert worker_files(path) == {}
    assert worker_files(None) is None


@pytest.mark.timeout(300)
def test_a_correct_notebook_with_20_mb_of_outputs_gets_full_marks(tmp_path, zygotes):
    """The solution with 20 MB of saved outputs in one cell (past the worker's file-size
    limit) is graded on its code: full marks."""
    from autograder.grader import Grader
    from autograder.kit import AssignmentKit
    from autograder.sandbox import Limits

    notebook = json.loads(config.source_notebook(ASSIGNMENT).read_text())
    code = next(cell for cell in notebook["cells"] if cell["cell_type"] == "code")
    code["outputs"] = [{"output_type": "stream", "name": "stdout", "text": "x" * OUTPUT_BYTES}]
    submission = tmp_path / f"{ASSIGNMENT}.ipynb"
    submission.write_text(json.dumps(notebook))
    assert submission.stat().st_size > Limits().file_bytes
    grader = Grader(AssignmentKit.load(ASSIGNMENT), seed=0, zygotes=zygotes)
    try:
        result = grader.grade("alice", submission)
    finally:
        grader.close()
    assert result.score == result.max_score, {p: r.message for p, r in result.parts.items()}
