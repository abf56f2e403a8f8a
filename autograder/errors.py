"""The grader's errors: what went wrong in a worker, in the sandbox, or in a reply, and whose it was.

Every `WorkerError` carries `origin`, the notebook whose worker or session it came from:
"student" or "reference" (set where the error is made: a `Worker` knows whose it is, a
`Session` whose notebook it talks to), or None for one made elsewhere. The grader tells a
student's failure (that part's verdict) from the reference's (the grader's own failure)
by it.
"""

from __future__ import annotations

from sandbox_worker import wire

ORIGINS = ("student", "reference", "grader")


class WorkerError(Exception):
    """Something went wrong in the worker.

    status: "error", "timeout", "memory" or "missing" (results.STATUSES without passed/failed).
    message: what the student may read.
    origin: "student", "reference" or "grader" (whose worker or session raised it), or None.
    """

    def __init__(self, message: str, status: str = "error", *, origin: str | None = None):
        super().__init__(message)
        if origin is not None and origin not in ORIGINS:
            raise ValueError(f"an error's origin is one of {ORIGINS}, not {origin!r}")
        self.message = message
        self.status = status
        self.origin = origin


class StudentException(WorkerError):
    """The student's code raised, or lacks what the grader asked for. The worker is still usable.

    type, detail: the exception's type name and (truncated) message.
    cell, line, code: where in the program it happened (0-based code cell index, line, source line), if known.
    index, results: for a batch, which request failed and the results of those before it.
    Each was checked where the reply came in (error_reports): a str cut to its cap and safe
    to write anywhere, a cell index of the program, a line from 1, an index of the batch; or None.
    """

    def __init__(
        self,
        message,
        status="error",
        *,
        type=None,
        detail=None,
        cell=None,
        line=None,
        code=None,
        index=None,
        results=None,
        origin=None,
    ):
        super().__init__(message, status, origin=origin)
        self.type, self.detail, self.cell, self.line, self.code = type, detail, cell, line, code
        self.index, self.results = index, results


class WorkerTimeout(WorkerError):
    """A request ran past its time limit; the worker was killed."""

    def __init__(self, message, *, origin=None):
        super().__init__(message, "timeout", origin=origin)


class WorkerDied(WorkerError):
    """The worker process ended by itself: os._exit, a signal, the CPU limit, memory."""

    def __init__(self, message, status="error", *, exit_code=None, signal=None, origin=None):
        super().__init__(message, status, origin=origin)
        self.exit_code, self.signal = exit_code, signal


class ProtocolError(WorkerError, wire.ProtocolError):
    """The worker's reply was malformed (student code may write on the pipe); the worker was killed."""


class BadReply(WorkerError):
    """A reply that is not what its request must return: the part's status is "error".

    origin: whose session's reply it was, so the grader can tell a student's bad reply
        (that part's error) from the reference's (the grader's own failure).
    """

    def __init__(self, message: str, *, origin: str | None = None):
        super().__init__(message, "error", origin=origin)


class SandboxError(RuntimeError):
    """The sandbox itself could not be set up: the grader's or the machine's problem, not the student's."""


class SandboxWarning(UserWarning):
    """The worker runs with weaker isolation than intended."""


class GraderError(RuntimeError):
    """Something is wrong on the instructor's side (the reference failed, a part is
    not defined): no student should be scored until it is fixed."""
