"""The copy of a submission that is put in the student's worker: its code, not its outputs.

The worker runs the program that notebook.py built from the submission; the notebook
file itself is only there for student code that opens it. Saved outputs (plots, long
logs, tens of MB in a notebook run before saving) are of no use to that code and would
not fit under the worker's file-size limit, so they are stripped here, before the
notebook reaches the worker, and the copy is bounded in size.
"""

from __future__ import annotations

import json
from pathlib import Path

#: The largest stripped notebook put in a worker: code and text are tens of kB, and a
#: copy must fit well under the worker's file-size limit (sandbox.Limits.file_bytes).
MAX_COPY_BYTES = 4 * 1024 * 1024


def worker_files(notebook: Path | None) -> dict[str, bytes] | None:
    """The files to put in a worker for `notebook`: {its name: its stripped bytes}; None
    for no notebook (the reference's worker). A notebook that cannot be parsed as JSON
    notebook, or whose stripped copy is over MAX_COPY_BYTES, is left out ({}): the
    program does not need the file, and neither kind is one Jupyter saved."""
    if notebook is None:
        return None
    stripped = stripped_notebook(notebook.read_bytes())
    if stripped is None or len(stripped) > MAX_COPY_BYTES:
        return {}
    return {notebook.name: stripped}


def stripped_notebook(data: bytes) -> bytes | None:
    """`data` (a notebook's bytes) without outputs: every code cell's outputs emptied and
    execution count cleared, every cell's attachments dropped; sources and metadata kept
    as they are. None when `data` is not a JSON notebook (an object with a list of cells)."""
    try:
        notebook = json.loads(data)
    except (UnicodeDecodeError, ValueError, RecursionError):
        return None
    cells = notebook.get("cells") if isinstance(notebook, dict) else None
    if not isinstance(cells, list):
        return None
    for cell in cells:
        if not isinstance(cell, dict):
            continue
        cell.pop("attachments", None)
        if cell.get("cell_type") == "code":
            cell["outputs"] = []
            cell["execution_count"] = None
    # nbformat's own layout (one-space indent, UTF-8 kept as it is)
    return (json.dumps(notebook, indent=1, ensure_ascii=False) + "\n").encode("utf-8")
