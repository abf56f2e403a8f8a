"""The worker's output: its stdout and stderr pipe, drained all the time, the first bytes kept."""

from __future__ import annotations

import os
import select
import threading


class OutputDrain(threading.Thread):
    """Reads the worker's stdout+stderr pipe all the time, keeping the first `limit` bytes.

    Draining never stops, so a student who prints without end never blocks; bytes past
    the limit are only counted. `text()` first takes whatever is already in the pipe, so
    everything printed before a reply is in the output read after it. Once `seal()`ed
    (just before the grader kills the worker) it keeps draining but drops what comes:
    what a dying sandbox prints (a traceback of its killed init, say) is not the
    student's output.
    """

    def __init__(self, fd: int, limit: int):
        super().__init__(daemon=True, name="worker-output")
        os.set_blocking(fd, False)
        self.fd, self.limit = fd, limit
        self.kept = bytearray()
        self.cut = 0
        self.eof = self.stopping = self.sealed = False
        self.lock = threading.Lock()

    def run(self):
        while not self.eof and not self.stopping:
            select.select([self.fd], [], [], 0.5)
            with self.lock:
                self._read_available()

    def _read_available(self):
        while not self.eof:
            try:
                chunk = os.read(self.fd, 1 << 16)
            except BlockingIOError:
                return
            except OSError:
                chunk = b""
            if not chunk:
                self.eof = True
                return
            if self.sealed:
                continue
            room = max(0, self.limit - len(self.kept))
            self.kept += chunk[:room]
            self.cut += len(chunk) - min(room, len(chunk))

    def text(self, more_cut: int = 0) -> str:
        with self.lock:
            if not self.eof and not self.stopping:
                self._read_available()
            text = self.kept.decode("utf-8", "replace")
            cut = self.cut + more_cut
        return text + (f"\n[... {cut} bytes cut]" if cut else "")

    def seal(self):
        """Keep what is printed up to now, and nothing after."""
        with self.lock:
            if not self.eof and not self.stopping:
                self._read_available()
            self.sealed = True

    def stop(self):
        self.stopping = True
        self.join(timeout=2)
