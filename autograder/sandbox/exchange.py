"""The request and reply exchange with a running worker: framing, deadlines, the reply's checks, its errors.

`Exchange` is the half of `Worker` that talks on the pipes once the worker runs: it sends
a request with a fresh id, reads the reply line within the deadline, checks that it
answers the request, and turns an error reply, a silence or a death into the
`WorkerError` it stands for (each with the worker's `origin`). It uses the state that
`Worker.__init__` and `Worker.launch` set (pipes, process, output drain, lock).
"""

from __future__ import annotations

import contextlib
import os
import select
import subprocess
import time
from typing import Any

from sandbox_worker import wire

from .. import error_reports
from ..errors import ProtocolError, SandboxError, WorkerDied, WorkerError, WorkerTimeout
from .diagnosis import death

# What one read of the reply pipe asks for: what a pipe holds, so no read returns less
# for it; a buffer past the allocator's mmap threshold (128 KiB) costs a mapping per read.
READ_BYTES = 1 << 16


class Exchange:
    """Requests and replies on a launched worker's pipes, and how the worker stops answering."""

    def request(self, op: dict, timeout: float) -> Any:
        """Send one request and return the decoded value of its reply.

        Raises StudentException (the worker stays usable), WorkerTimeout, WorkerDied or
        ProtocolError (the worker is then dead), wire.ProtocolError if `op` itself
        cannot be encoded, and ValueError if the worker rejects `op` as malformed.
        """
        if not isinstance(op, dict) or op.get("op") in wire.SETUP_OPERATIONS:
            raise ValueError("a request is a dict with an op other than 'program' and 'file'")
        if not self._program_ran and not self._closed:
            raise SandboxError("call start() before request()")
        with self._in_flight():
            return self._exchange(op, time.monotonic() + timeout, describe_request(op), timeout)

    @contextlib.contextmanager
    def _in_flight(self):
        """Mark a request as waiting, so a close() from another thread leaves the pipes to it."""
        with self._lock:
            self._require_running()
            self._busy = True
        try:
            yield
        finally:
            with self._lock:
                self._busy = False
                closed = self._closed
            if closed:
                self._release()

    def _exchange(self, op, deadline, what, timeout) -> Any:
        """Send `op` with a fresh id and return the value of its reply."""
        self._next_id += 1
        message = {**op, "id": self._next_id}
        self._send(message, deadline, what, timeout)
        return self._result(self._receive(deadline, what, timeout), message)

    def _require_running(self) -> None:
        if self._closed:
            raise WorkerDied(f"the {self.name} worker was closed", origin=self.origin)
        if self._ended is not None:
            raise WorkerDied(
                f"the {self.name} worker is no longer running ({self._ended.message})",
                self._ended.status if isinstance(self._ended, WorkerDied) else "error",
                origin=self.origin,
            )
        if self._process is None:
            raise SandboxError("the worker was not started")

    def _send(self, message, deadline, what, timeout) -> None:
        line = memoryview(wire.dumps(message))  # before writing: a bad request leaves the worker intact
        fd = self._fds["requests"]
        while line:
            left = deadline - time.monotonic()
            if left <= 0:
                raise self._timed_out(what, timeout)
            try:
                line = line[os.write(fd, line) :]
            except BlockingIOError:  # the pipe is full: wait until the worker reads
                select.select([], [fd], [], left)
            except BrokenPipeError:
                raise self._died() from None

    def _receive(self, deadline, what, timeout) -> Any:
        """The next reply line, decoded; the worker's death or silence past `deadline` raises."""
        replies, status = self._fds["replies"], self._fds["status"]
        scanned = 0
        while (newline := self._buffer.find(b"\n", scanned)) < 0:
            scanned = len(self._buffer)
            if scanned > wire.MAX_MESSAGE_BYTES:
                raise self._malformed(f"a reply longer than {wire.MAX_MESSAGE_BYTES} bytes")
            left = deadline - time.monotonic()
            if left <= 0:
                raise self._timed_out(what, timeout)
            readable, _, _ = select.select([replies, status], [], [], left)
            if replies in readable:
                chunk = os.read(replies, READ_BYTES)
                if not chunk:
                    raise self._died()
                self._buffer += chunk
            elif status in readable:
                raise self._died()  # the worker ended while a process it forked still holds the pipe
        line = bytes(self._buffer[:newline])
        del self._buffer[: newline + 1]
        try:
            return wire.loads(line)
        except wire.ProtocolError as error:
            raise self._malformed(str(error)) from None

    def _result(self, reply, message) -> Any:
        """The value of a reply, or the exception it stands for."""
        if not isinstance(reply, dict) or reply.get("id") != message["id"] or ("ok" in reply) == ("error" in reply):
            raise self._malformed("a reply that does not answer the request")
        cut = reply.get(wire.CUT, 0)
        if isinstance(cut, int) and not isinstance(cut, bool) and cut >= 0:
            self._worker_cut = cut
        if "ok" in reply:
            return reply["ok"]
        details = reply["error"]
        if not isinstance(details, dict) or not isinstance(details.get("message"), str):
            raise self._malformed("an error reply without a message")
        return self._raise(details, message)

    def _raise(self, details, request):
        """Raise the exception that the error reply `details` to `request` stands for (see
        error_reports.error_for); a reply of no known kind is malformed."""
        kind = details.get("kind")
        if not isinstance(kind, str) or kind not in wire.ERROR_KINDS:
            raise self._malformed(f"an error of unknown kind {str(kind)[:40]!r}")
        raise error_reports.error_for(details, request, self._cell_count, self.origin)

    # -------------------------------------------------------- endings

    def _stop(self, reason: WorkerError | SandboxError) -> None:
        """Kill the worker and remember why it stopped answering."""
        self._ended = reason if isinstance(reason, WorkerError) else WorkerError(str(reason), origin=self.origin)
        self._kill()

    def _kill(self) -> None:
        """Kill every process of the worker; its output stays what it was until now."""
        if self._drain is not None:
            self._drain.seal()
        self._process.kill()

    def _timed_out(self, what, timeout) -> WorkerTimeout:
        error = WorkerTimeout(
            f"{what} did not finish within {timeout:g} s, so the worker was stopped", origin=self.origin
        )
        self._stop(error)
        return error

    def _malformed(self, detail) -> ProtocolError:
        error = ProtocolError(
            f"the worker's reply was malformed ({detail[:200]}); "
            "the student's code may have written on the grader's pipe",
            origin=self.origin,
        )
        self._stop(error)
        return error

    def _died(self) -> WorkerDied:
        """How the worker ended, read from its init's report on the status pipe."""
        try:
            self._process.popen.wait(timeout=5)
            error = death(
                wire.read_exit_record(self._fds["status"]), self.limits, self._process.oom_kills(), origin=self.origin
            )
            if self._closed:
                error = WorkerDied(f"the {self.name} worker was closed while it was answering", origin=self.origin)
        except subprocess.TimeoutExpired:  # still running: the student's code closed the grader's pipe
            error = WorkerDied(
                "the worker stopped answering: its end of the grader's pipe was closed", origin=self.origin
            )
        self._stop(error)
        return error


def describe_request(op) -> str:
    """A short, student-readable name for a request: `call get_action`, `new QLearning`."""
    kind = op.get("op")
    target = op.get("method") or op.get("class") or op.get("name") or op.get("attribute")
    if kind == "batch" and isinstance(op.get("ops"), list):
        return f"a batch of {len(op['ops'])} requests"
    return " ".join(str(part) for part in (kind, target) if part)[:80] or "the request"
