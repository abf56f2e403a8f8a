"""IPython syntax in a student's cell, found by IPython's rule and removed.

A Jupyter cell may hold syntax that only IPython runs: a cell magic on its first line
(`%%time`), and line magics or shell commands (`%pip install ...`, `!ls`). The worker runs
plain Python, so `strip_ipython` takes them out and says what it took.

A line holds a line magic or shell command when Python's tokenizer, reading the cell with
the magic lines before it taken out, starts a statement there whose first character is
`%` or `!`. This is the rule of IPython's input transformer for escaped commands
(`IPython.core.inputtransformer2.EscapedCommand`), except that IPython leaves in place a
statement that starts with the operator `%=` or `!=` (no Python either: removed here). Lines inside
a string, inside brackets or after a backslash continuation start no statement, so
`x = (a\\n% b)` keeps its `%`. IPython tokenizes the whole cell again after each magic it
finds; here the tokenizer starts afresh on the line after each one instead, so each line
is read at most twice and the cost is linear in the cell's length whatever the cell holds.
Nothing is executed.
"""

from __future__ import annotations

import re
import tokenize

# Cell magics whose body is Python: only the magic line is removed. A cell under any
# other cell magic (%%bash, %%writefile, %%html, ...) is not Python and is left out.
PYTHON_CELL_MAGICS = frozenset({"time", "timeit", "capture", "prun", "debug"})

REMOVED_LINE = "pass  # IPython line removed"
"""What a line magic or shell command is replaced by (a statement, so line numbers stay)."""

ESCAPES = ("%", "!")
"""The characters a statement that is IPython's, not Python's, starts with."""

_LINE = re.compile(r"[^\r\n]*(?:\r\n|\r|\n)|[^\r\n]+\Z")
_LAYOUT = frozenset({tokenize.INDENT, tokenize.DEDENT, tokenize.NL, tokenize.COMMENT})


def _lines(source: str) -> list[str]:
    """`source` split into lines as Python splits it (at \\n, \\r\\n and \\r), each with its line ending,
    so that a row here is a row in the traceback of the program the worker runs."""
    return _LINE.findall(source)


def _next_magic(lines: list[str], start: int, end: int) -> tuple[int | None, int]:
    """Tokenize `lines[start:end]` up to the first statement that starts with an escape.

    Return (the index of its line, the index to read on from), or (None, end) when no
    statement there is one. A dedent to no outer level (Python's IndentationError) returns
    (None, its line), so that the lines after such an error are read as well. Where a line
    starts a statement depends only on the lines before it, so the lines after `end` are
    not needed.
    """
    feed = (lines[i].rstrip("\r\n") + "\n" for i in range(start, end))  # the tokenizer wants "\n" endings
    at_statement_start = True
    try:
        for token in tokenize.generate_tokens(lambda: next(feed, "")):
            if token.type in _LAYOUT:
                continue
            row = start + token.start[0] - 1
            if at_statement_start and token.string.startswith(ESCAPES):
                return row, row + 1
            at_statement_start = token.type == tokenize.NEWLINE
    except IndentationError as error:
        return None, start + error.lineno - 1  # never the first line read: it cannot dedent
    except tokenize.TokenError:
        pass  # the lines end inside a string or brackets: no statement starts after
    return None, end


def magic_rows(lines: list[str]) -> list[int]:
    """The indexes (increasing) of the `lines` of a cell that hold a line magic or shell command.
    Only a line whose first character after its indentation is an escape can hold one, so the
    tokenizer reads no further than the last such line, and not at all in a cell without one."""
    candidates = [i for i, line in enumerate(lines) if line.lstrip(" \t\f").startswith(ESCAPES)]
    rows, start, end = [], 0, (candidates[-1] + 1 if candidates else 0)
    while start < end:
        row, start = _next_magic(lines, start, end)
        if row is not None:
            rows.append(row)
    return rows


def cell_magic(source: str) -> str | None:
    """The name of the cell magic the cell starts with (`%%time` -> "time"), or None."""
    first = next((line.strip() for line in source.splitlines() if line.strip()), "")
    if not first.startswith("%%"):
        return None
    return first[2:].split(maxsplit=1)[0] if first[2:].strip() else ""


def strip_ipython(source: str) -> tuple[str | None, list[str]]:
    """Remove IPython syntax from a cell and return (the new source, the removed lines).

    A cell magic whose body is Python (%%time, %%capture, ...) loses its first line; a
    cell under any other cell magic (%%bash, %%writefile, ...) is not Python, and None
    is returned instead of a source. Line magics and shell commands (`%pip ...`,
    `!ls`) are replaced by `pass` at their indentation, with their line ending, so that
    the line numbers stay the same. The removed lines are returned stripped, in the order
    they appear. Linear in len(source).
    """
    removed: list[str] = []
    magic = cell_magic(source)
    if magic is not None:
        lines = source.splitlines(keepends=True)
        first = next(i for i, line in enumerate(lines) if line.strip())
        removed.append(lines[first].strip())
        if magic not in PYTHON_CELL_MAGICS:
            return None, removed
        lines[first] = "\n" if lines[first].endswith("\n") else ""
        source = "".join(lines)
    lines = _lines(source)
    rows = magic_rows(lines)
    for row in rows:
        line = lines[row]
        removed.append(line.strip())
        body = line.rstrip("\r\n")
        indent = body[: len(body) - len(body.lstrip(" \t\f"))]
        lines[row] = indent + REMOVED_LINE + line[len(body) :]
    return ("".join(lines) if rows else source), removed
