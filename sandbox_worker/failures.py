"""The error part of a reply: `Failure`, and what a reply tells of an exception from student code."""

import re
import traceback

from .values import ProtocolError

MESSAGE_CHARS = 500  # how much of an exception's message goes back to the grader
CELL_NAME = re.compile(r"<cell (\d+)>")


class Failure(Exception):
    """A request that could not be answered; `details` is the error part of the reply.

    details["kind"] is one of `wire.ERROR_KINDS`: "student" (the student's code raised),
    "missing" (no such class, function or attribute), "unencodable" (the result has no
    plain-data form or is too large), "bad_request" (the grader asked for something
    malformed), "file" (a submission file could not be written), "internal" (the worker's
    own code failed, perhaps because the student's code broke something it relies on).
    """

    def __init__(self, kind, message, error=None, **details):
        super().__init__(message)
        self.error = error  # the student's exception, kept here (never sent)
        self.details = {"kind": kind, "message": message, **details}


def internal(error) -> dict:
    """The details of an "internal" error reply: the worker's own code raised `error`."""
    return {"kind": "internal", "message": f"{type(error).__name__}: {safe_str(error)}"[:MESSAGE_CHARS]}


def unencodable(error) -> dict:
    """The details of an "unencodable" error reply: encoding the reply raised `error`."""
    text = str(error) if isinstance(error, ProtocolError) else f"{type(error).__name__}: {safe_str(error)}"
    return {"kind": "unencodable", "message": text[:MESSAGE_CHARS]}


def safe_str(value) -> str:
    """str(value), which runs the student's __str__: never let it raise or run long."""
    try:
        text = str(value)
        return text if isinstance(text, str) else "<unprintable>"
    except BaseException:
        return "<unprintable>"


def describe(error, cells) -> dict:
    """Type, short message and place (cell, line, source) of an exception from student code
    run from `cells` (the program's cell sources, or None before the program)."""
    message = safe_str(error)
    cell, line = location(error)
    return {
        "type": type(error).__name__,
        "message": message[:MESSAGE_CHARS],
        "cell": cell,
        "line": line,
        "code": source_line(cells, cell, line),
        "memory": isinstance(error, MemoryError) or "allocate memory" in message or "not enough memory" in message,
    }


def location(error) -> tuple:
    """(cell index, line) of the innermost frame in a student cell, or (None, None)."""
    cell = line = None
    if isinstance(error, SyntaxError) and CELL_NAME.fullmatch(str(error.filename)):
        return int(CELL_NAME.fullmatch(error.filename).group(1)), error.lineno
    for frame, lineno in traceback.walk_tb(error.__traceback__):
        match = CELL_NAME.fullmatch(frame.f_code.co_filename)
        if match:
            cell, line = int(match.group(1)), lineno
    return cell, line


def source_line(cells, cell, line):
    """The stripped text of `line` (from 1) of cell `cell`, at most 200 characters, or None."""
    if cell is None or line is None or not cells or cell >= len(cells):
        return None
    lines = cells[cell].splitlines()
    return lines[line - 1].strip()[:200] if 0 < line <= len(lines) else None


def cell_error(index, details) -> tuple:
    """(cell index, exception type, message with its line) for the program report."""
    where = f" (line {details['line']})" if details.get("line") else ""
    return (index, details["type"], details["message"] + where)
