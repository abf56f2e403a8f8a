"""Checks of what a worker says about errors: its program report and its error replies.

Student code can reach the worker's own server and make it send anything, so nothing in
these is believed as it comes: each field is type- and range-checked, and its text made
safe and cut to its cap (`bounds`), here, where it enters the grader. What an honest
worker can never send (a cell index that is not an index of the program) makes the
report malformed (None); what student code can make an honest worker say (an exception
whose traceback names a made-up cell, a SyntaxError with an odd line) is dropped.
`error_for` turns an error reply into the exception it stands for, the same for a
worker's reply and for an in-kernel session's.
"""

from __future__ import annotations

from sandbox_worker import wire

from .bounds import CODE_CHARS, MESSAGE_CHARS, NAME_CHARS, clean_text, text_or_none
from .errors import StudentException, WorkerError


def _is_index(value, count: int) -> bool:
    """A real int (not a bool) in range(count)."""
    return type(value) is int and 0 <= value < count


def cell_errors(report, cell_count: int) -> list[tuple[int, str, str]] | None:
    """The (cell index, type name, message) of each cell that raised, from the report of
    a program of `cell_count` cells; None if the report is malformed.

    An honest worker reports each cell at most once, in order, so a report is malformed
    unless its indexes increase strictly and lie in range(cell_count): it then holds at
    most `cell_count` errors, and the work of reading it is linear in the program's size.
    Names and messages come back cut to NAME_CHARS and MESSAGE_CHARS and made safe.
    """
    errors = report.get("cell_errors") if isinstance(report, dict) else None
    if not isinstance(errors, list) or len(errors) > cell_count:
        return None
    checked, last = [], -1
    for error in errors:
        if not (
            isinstance(error, tuple)
            and len(error) == 3
            and _is_index(error[0], cell_count)
            and error[0] > last
            and isinstance(error[1], str)
            and isinstance(error[2], str)
        ):
            return None
        last = error[0]
        checked.append((error[0], clean_text(error[1], NAME_CHARS), clean_text(error[2], MESSAGE_CHARS)))
    return checked


def error_text(details: dict) -> str:
    """The error reply's message, made safe and cut to MESSAGE_CHARS (the caller has
    checked it is a str)."""
    return clean_text(details["message"], MESSAGE_CHARS)


def student_fields(details: dict, cell_count: int) -> dict:
    """Where and what the student's exception was, from a "student" error reply: type,
    detail (its message), cell, line, code; each field None where it is missing or wrong.

    cell is an index of the program (of `cell_count` cells) and line a line number from 1;
    code (the source line) is kept only with both.
    """
    cell = details.get("cell") if _is_index(details.get("cell"), cell_count) else None
    line = details.get("line") if cell is not None and type(details.get("line")) is int else None
    if line is not None and line < 1:
        line = None
    return {
        "type": text_or_none(details.get("type"), NAME_CHARS),
        "detail": error_text(details),
        "cell": cell,
        "line": line,
        "code": text_or_none(details.get("code"), CODE_CHARS) if line is not None else None,
    }


def batch_position(details: dict, request: dict) -> dict:
    """Which request of a batch failed (index) and the results of those before it
    (results), from an error reply to `request`; both None unless they fit the batch."""
    ops = request.get("ops") if request.get("op") == "batch" else None
    index, results = details.get("index"), details.get("results")
    if not isinstance(ops, list) or not _is_index(index, len(ops)):
        return {"index": None, "results": None}
    return {"index": index, "results": results if isinstance(results, list) and len(results) == index else None}


def student_message(fields: dict) -> str:
    """`Type: message (line L of code cell C: `source`)`, what the student may read, from
    `student_fields`. Cells are counted from 1 here, as a person counts them."""
    text = f"{fields['type'] or 'an exception'}: {fields['detail']}"
    if fields["line"] is not None:
        text += f" (line {fields['line']} of code cell {fields['cell'] + 1}"
        text += f": `{fields['code']}`)" if fields["code"] is not None else ")"
    return text


def error_for(details: dict, request: dict, cell_count: int, origin: str) -> Exception:
    """The exception that the error reply `details` to `request` stands for, with `origin`
    (whose worker or session answered) and every field checked and made safe first.

    The caller has checked that details["message"] is a str and details["kind"] one of
    wire.ERROR_KINDS; a cell index must lie in range(cell_count), the cells of the program
    the request ran after. "student", "missing", "unencodable" and "internal" give a
    StudentException (its status "error", "memory" or "missing"), "file" a WorkerError and
    "bad_request" a ValueError.
    """
    kind, text = details["kind"], error_text(details)
    where = batch_position(details, request)
    if kind == "student":
        status = "memory" if details.get("memory") is True else "error"
        fields = student_fields(details, cell_count)
        return StudentException(student_message(fields), status, **fields, **where, origin=origin)
    if kind == "missing":
        return StudentException(text, "missing", **where, origin=origin)
    if kind == "unencodable":
        return StudentException(
            f"the code returned a value the grader cannot read: {text}", "error", **where, origin=origin
        )
    if kind == "file":
        return WorkerError(f"the submission's files could not be put in the worker's folder: {text}", origin=origin)
    if kind == "internal":
        return StudentException(f"the worker could not handle the request: {text}", "error", **where, origin=origin)
    if kind == "bad_request":
        return ValueError(f"the worker rejected the request: {text}")
    raise ValueError(f"{kind!r} is not one of {wire.ERROR_KINDS}")
