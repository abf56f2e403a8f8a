"""IPython syntax in a student's cell, found and removed in one pass.

A Jupyter cell may hold syntax that only IPython runs: a cell magic on its first line
(`%%time`), and line magics or shell commands (`%pip install ...`, `!ls`) where a
statement would start. The worker runs plain Python, so `strip_ipython` takes them out
and says what it took.

Whether a line starts a statement depends on everything before it: an open bracket, an
open string or a backslash at the end of the previous line each make it a continuation.
`_magic_rows` reads the cell once, line by line, and carries only that state from one
line to the next (the open string's quotes, the number of open brackets, the trailing
backslash); each line is scanned with regular expressions that move forward only. Its
cost is linear in the cell's length whatever the cell holds, and nothing is executed.
Lines are split as Python splits them (at \\n, \\r\\n and \\r), so a row here is a row
in the traceback of the program the worker runs. In a cell that Python cannot compile
anyway (an unclosed one-line string, a dedent to no outer level) the scan goes on where
Python's tokenizer would stop, and may remove a magic line after the error.
"""

from __future__ import annotations

import re

# Cell magics whose body is Python: only the magic line is removed. A cell under any
# other cell magic (%%bash, %%writefile, %%html, ...) is not Python and is left out.
PYTHON_CELL_MAGICS = frozenset({"time", "timeit", "capture", "prun", "debug"})

REMOVED_LINE = "pass  # IPython line removed"
"""What a line magic or shell command is replaced by (a statement, so line numbers stay)."""

_LINE = re.compile(r"[^\r\n]*(?:\r\n|\r|\n)|[^\r\n]+\Z")
_INDENT = re.compile(r"[ \t\f]*")  # what Python's tokenizer counts as indentation
_LINE_END = re.compile(r"\\(?:\r\n|\r|\n)?\Z")  # a backslash that ends the line
# Outside a string, the characters that change the state: a comment, a bracket, a quote,
# a backslash. Inside a string, its closing quote character or a backslash (an escape).
_CODE_STOP = re.compile(r"[#()\[\]{}'\"\\]")
_STRING_STOP = {quote: re.compile(r"[\\" + quote[0] + "]") for quote in ("'", '"', "'''", '"""')}


def _lines(source: str) -> list[str]:
    """`source` split into lines as Python splits it, each with its line ending."""
    return _LINE.findall(source)


class _Scanner:
    """The state a line inherits from the lines before it, and the scan that updates it.

    quote: the closing quotes of the string still open at the end of the last line
        (a triple-quoted string, or a single-quoted one continued by a backslash), or None.
    depth: the number of brackets still open (a stray closing bracket counts as none).
    continued: whether the last line ended with a backslash outside a string after
        some code of its statement (a backslash with nothing before it joins nothing:
        the statement then starts on the next line, as Python reads it).
    """

    def __init__(self) -> None:
        self.quote: str | None = None
        self.depth = 0
        self.continued = False

    def at_statement_start(self) -> bool:
        """Whether the next line begins a new statement (it continues nothing)."""
        return self.quote is None and self.depth == 0 and not self.continued

    def scan(self, line: str) -> None:
        """Read one line (with its ending) and update the state; each character is looked at once or twice."""
        was_continued, self.continued = self.continued, False
        position = 0
        while position < len(line):
            if self.quote is not None:
                position = self._in_string(line, position)
                continue
            found = _CODE_STOP.search(line, position)
            if found is None:
                return
            char, position = found.group(), found.end()
            if char == "#":
                return  # a comment runs to the end of the line
            if char in "([{":
                self.depth += 1
            elif char in ")]}":
                self.depth = max(0, self.depth - 1)
            elif char == "\\":
                if _LINE_END.match(line, position - 1):  # elsewhere a backslash is a stray character
                    self.continued = was_continued or bool(line[: position - 1].strip(" \t\f"))
            else:
                triple = line.startswith(char * 3, position - 1)
                self.quote = char * 3 if triple else char
                position += 2 if triple else 0

    def _in_string(self, line: str, position: int) -> int:
        """Scan the open string from `position`; return where scanning goes on."""
        quote = self.quote
        found = _STRING_STOP[quote].search(line, position)
        if found is None:
            if len(quote) == 1:
                self.quote = None  # a one-line string the line ends unclosed: Python stops there too
            return len(line)
        start = found.start()
        if found.group() == "\\":
            if line.startswith("\r\n", start + 1):
                return start + 3
            return start + 2  # the escaped character (a newline continues the string)
        if line.startswith(quote, start):
            self.quote = None
            return start + len(quote)
        return start + 1  # one quote character inside a triple-quoted string


def _magic_rows(source: str) -> list[int]:
    """The rows (1-based, increasing) holding an IPython line magic or shell command:
    lines that start with % or ! (after spaces, tabs or form feeds) where a Python
    statement would start. Lines inside a string, inside brackets or after a backslash
    continuation are left alone, so `x = (a\\n% b)` keeps its `%`. Linear in len(source)."""
    rows, scanner = [], _Scanner()
    for row, line in enumerate(_lines(source), start=1):
        if scanner.at_statement_start() and line.startswith(("%", "!"), _INDENT.match(line).end()):
            rows.append(row)  # it becomes `pass`: nothing on it opens a string or a bracket
            continue
        scanner.scan(line)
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
    `!ls`) are replaced by `pass`, so that the line numbers stay the same. The removed
    lines are returned stripped, in the order they appear. Linear in len(source).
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
    rows = _magic_rows(source)
    if rows:
        lines = _lines(source)
        for row in rows:
            line = lines[row - 1]
            removed.append(line.strip())
            indent = _INDENT.match(line).group()
            ending = line[len(line.rstrip("\r\n")):]
            lines[row - 1] = indent + REMOVED_LINE + ending
        source = "".join(lines)
    return source, removed
