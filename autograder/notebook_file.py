"""Reading a submitted notebook file, within the caps of `bounds`.

`read_notebook` gives the notebook, validated by nbformat, or raises `SubmissionError`
with a message that says what is wrong and what to do; whatever the file holds (any
size, any nesting, any number of cells or JSON objects), the time and memory it takes
are bounded by the caps, and what it holds raises nothing else.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import nbformat

from .bounds import NOTEBOOK_BYTES, NOTEBOOK_CELLS, NOTEBOOK_CONTAINERS, MiB

NBFORMAT_MAJOR = 4


class SubmissionError(ValueError):
    """The submission cannot be turned into a program; the message says why and what to fix."""


def read_notebook(path: Path) -> nbformat.NotebookNode:
    """Read and validate a notebook file, or raise SubmissionError saying what is wrong.

    At most bounds.NOTEBOOK_BYTES are read, holding at most bounds.NOTEBOOK_CONTAINERS JSON
    objects and arrays, and at most bounds.NOTEBOOK_CELLS cells are given to nbformat, so
    the time and memory this takes are bounded whatever the file holds; JSON nested too
    deep to parse is a SubmissionError too.
    """
    if not path.exists():
        raise SubmissionError(f"{path.name} does not exist; submit the .ipynb file of the assignment")
    if not path.is_file():
        raise SubmissionError(f"{path.name} is not a file (a folder?); submit the .ipynb file itself")
    try:
        with path.open("rb") as file:
            data = file.read(NOTEBOOK_BYTES + 1)  # not the whole of a file of any size
        if len(data) > NOTEBOOK_BYTES:
            raise SubmissionError(
                f"{path.name} is larger than {NOTEBOOK_BYTES // MiB} MiB, more than the grader reads; clear its "
                "outputs (in Jupyter: Edit > Clear Outputs of All Cells), save it and submit it again"
            )
        text = data.decode("utf-8")
        if text.count("{") + text.count("[") > NOTEBOOK_CONTAINERS:  # before json.loads builds them all
            raise SubmissionError(
                f"{path.name} holds more than {NOTEBOOK_CONTAINERS} JSON objects and lists (in its outputs, most "
                "likely), more than the grader reads; clear its outputs (in Jupyter: Edit > Clear Outputs of All "
                "Cells), save it and submit it again"
            )
    except UnicodeDecodeError:
        raise SubmissionError(
            f"{path.name} is not a text file (not UTF-8), so it is not a Jupyter notebook; "
            "submit the .ipynb file that Jupyter saved (File > Download in Jupyter or Colab)"
        ) from None
    except OSError as error:
        raise SubmissionError(f"{path.name} cannot be read: {error.strerror}") from None
    if not text.strip():
        raise SubmissionError(f"{path.name} is empty; save the notebook in Jupyter and submit it again")
    try:
        data = json.loads(text)
    except json.JSONDecodeError as error:
        raise SubmissionError(
            f"{path.name} is not valid JSON (line {error.lineno}, column {error.colno}: {error.msg}), so Jupyter "
            "cannot open it either; was it edited by hand or cut off? Submit the .ipynb file as Jupyter saved it"
        ) from None
    except RecursionError:
        raise SubmissionError(
            f"{path.name} is JSON nested far deeper than any notebook, so it is not one; submit the .ipynb file "
            "as Jupyter saved it"
        ) from None
    if not isinstance(data, dict) or "cells" not in data and "worksheets" not in data:
        raise SubmissionError(
            f"{path.name} is JSON but not a Jupyter notebook (it has no cells); submit the assignment's .ipynb file"
        )
    cells = data.get("cells")
    if isinstance(cells, list) and len(cells) > NOTEBOOK_CELLS:
        raise SubmissionError(
            f"{path.name} has {len(cells)} cells, more than the {NOTEBOOK_CELLS} the grader reads; put your "
            "answers into a fresh copy of the exercise notebook and submit that"
        )
    major = data.get("nbformat")
    if major != NBFORMAT_MAJOR:
        raise SubmissionError(
            f"{path.name} is a notebook in format version {major!r}, but version {NBFORMAT_MAJOR} is needed; "
            "open it in a current Jupyter (or Colab) and save it again, or start from the exercise notebook"
        )
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # e.g. missing cell ids, which nbformat fills in
            nb = nbformat.reads(text, as_version=NBFORMAT_MAJOR)
            nbformat.validate(nb)
    except nbformat.ValidationError as error:
        where = "/".join(str(p) for p in getattr(error, "absolute_path", ()) or ())
        raise SubmissionError(
            f"{path.name} is not a valid notebook ({error.message}{f' at {where}' if where else ''}); "
            "save it again in Jupyter, or copy your answers into a fresh copy of the exercise notebook"
        ) from None
    except Exception as error:  # nbformat raises various errors for malformed structures
        raise SubmissionError(
            f"{path.name} is not a valid notebook ({type(error).__name__}: {error}); "
            "save it again in Jupyter, or copy your answers into a fresh copy of the exercise notebook"
        ) from None
    return nb
