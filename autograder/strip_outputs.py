"""Stored notebooks kept clean: what running or viewing a notebook adds, removed in place.

The repository stores the instructor's notebooks (solutions/) and the student copies
(exercises/) without outputs, execution counts or run metadata, so that a diff shows
only what changed in the course, and no output of a solution reaches a student copy.
`make exercises` runs this on solutions/ before nbgrader generates exercises/.

    python -m autograder.strip_outputs solutions/*/*.ipynb
"""

from __future__ import annotations

from pathlib import Path

import nbformat

from .notebook_file import NBFORMAT_MAJOR

# Cell metadata that records how a cell was last run or shown, not what it is.
VOLATILE_CELL_METADATA = ("collapsed", "scrolled", "execution", "ExecuteTime")


def strip_notebook(path: str | Path) -> bool:
    """Remove from the notebook file at `path`, in place, everything that running or
    viewing it adds: outputs, execution counts, timing and view metadata, and the
    kernel's language details (only language_info.name is kept). nbgrader metadata
    and cell ids are kept. Return whether the file changed (it is only rewritten then)."""
    path = Path(path)
    before = path.read_text(encoding="utf-8")
    nb = nbformat.reads(before, as_version=NBFORMAT_MAJOR)
    for cell in nb.cells:
        if cell.cell_type == "code":
            cell.outputs = []
            cell.execution_count = None
        for key in VOLATILE_CELL_METADATA:
            cell.metadata.pop(key, None)
    language = nb.metadata.get("language_info")
    if isinstance(language, dict):
        nb.metadata["language_info"] = {"name": language["name"]} if "name" in language else {}
    after = nbformat.writes(nb) + "\n"
    if after == before:
        return False
    path.write_text(after, encoding="utf-8")
    return True


def main(argv: list[str] | None = None) -> int:
    """`python -m autograder.strip_outputs NOTEBOOK...`: strip stored notebooks in place."""
    import argparse

    parser = argparse.ArgumentParser(prog="python -m autograder.strip_outputs", description=main.__doc__)
    parser.add_argument(
        "notebooks",
        nargs="+",
        metavar="NOTEBOOK",
        help="notebooks to strip of outputs, execution counts and run metadata",
    )
    args = parser.parse_args(argv)
    for notebook in args.notebooks:
        if strip_notebook(notebook):
            print(f"stripped {notebook}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
