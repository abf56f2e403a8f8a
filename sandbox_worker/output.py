"""Capped output: what the student's Python code prints, one budget for stdout and stderr together."""

import io
import os


class OutputBudget:
    """What Python code may still print: one budget for stdout and stderr together.

    Past the budget a write costs only a length count, so printing 50 MB on one line
    neither fills the pipe nor slows the grader. The count is reported as `cut`.
    """

    def __init__(self, limit):
        self.left = limit
        self.cut = 0

    def write(self, fd, data, length):
        """Write what fits of `data` (str or bytes, `length` long) on `fd`; count the rest in `cut`."""
        if self.left <= 0:
            self.cut += length
            return
        piece = data[: self.left]
        self.cut += length - len(piece)
        raw = piece.encode("utf-8", "replace") if isinstance(piece, str) else bytes(piece)
        self.left -= len(raw)
        while raw:
            try:
                raw = raw[os.write(fd, raw) :]
            except OSError:
                return


class CappedBytes(io.RawIOBase):
    """sys.stdout.buffer: bytes written through the shared budget."""

    def __init__(self, fd, budget):
        self._fd, self._budget = fd, budget

    def writable(self):
        return True

    def write(self, data):
        data = memoryview(data).cast("B")
        self._budget.write(self._fd, data, len(data))
        return len(data)

    def fileno(self):
        return self._fd


class CappedText(io.TextIOBase):
    """sys.stdout and sys.stderr: unbuffered text written through the shared budget."""

    def __init__(self, fd, budget, name):
        self._fd, self._budget, self._name = fd, budget, name
        self.buffer = CappedBytes(fd, budget)

    encoding = "utf-8"
    errors = "replace"

    @property
    def name(self):
        return self._name

    def writable(self):
        return True

    def write(self, text):
        if not isinstance(text, str):
            raise TypeError(f"write() argument must be str, not {type(text).__name__}")
        self._budget.write(self._fd, text, len(text))
        return len(text)

    def fileno(self):
        return self._fd

    def isatty(self):
        return False
