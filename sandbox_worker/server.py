"""The worker's request loop: hello, one reply line per request line, until "stop" or the grader is gone.

The server owns the pipes, the output budget and the process; what each request does is
`Operations`' job. Replies follow `wire`: {"id", "ok": value} or {"id", "error": details},
with `wire.CUT` once the student's prints were cut.
"""

import os
import sys
import time
import types

from . import wire
from .failures import MESSAGE_CHARS, unencodable
from .libraries import preload
from .operations import Operations
from .output import CappedText, OutputBudget


class Server:
    """One worker's server: the request and reply pipes, the output budget, the operations."""

    def __init__(self, config, facts):
        self.config = config
        self.facts = facts
        self.requests = os.fdopen(config["fds"]["requests"], "rb", buffering=1 << 16)
        self.reply_fd = config["fds"]["replies"]
        self.main_pid = os.getpid()
        self.worker_module = sys.modules["__main__"]  # kept: this module's code is still running
        self.operations = Operations(student_main_module(), config["seed"], after_student_code=self.fork_guard)
        self.budget = OutputBudget(config["limits"]["output_bytes"])

    def serve(self):
        """Preload, cap the output, say hello, then answer one request per line until "stop" or EOF.
        Never returns."""
        try:
            started = time.perf_counter()
            preload(self.config["preload"])
            self.facts["import_seconds"] = time.perf_counter() - started
        except BaseException as error:
            self.send({"hello": {"problem": f"could not import: {type(error).__name__}: {error}"[:MESSAGE_CHARS]}})
            os._exit(1)
        sys.stdout = CappedText(1, self.budget, "<stdout>")
        sys.stderr = CappedText(2, self.budget, "<stderr>")
        self.send({"hello": self.facts})
        while True:
            line = self.requests.readline(wire.MAX_MESSAGE_BYTES + 1)
            if not line:
                os._exit(0)  # the grader is gone
            if not line.endswith(b"\n"):
                self.skip_rest_of_line()
                self.send({"id": None, "error": {"kind": "bad_request", "message": "request too long"}})
                continue
            reply, stop = self.answer(line)
            self.send(reply)
            if stop:
                os._exit(0)

    def skip_rest_of_line(self):
        """Read and drop the rest of a request line that is over the size cap."""
        while True:
            chunk = self.requests.readline(1 << 20)
            if not chunk or chunk.endswith(b"\n"):
                return

    def answer(self, line):
        """(reply, stop) for one request line; the reply is {"id", "ok": value} or {"id", "error": details}."""
        try:
            request = wire.loads(line)
        except wire.ProtocolError as error:
            return {"id": None, "error": {"kind": "bad_request", "message": str(error)}}, False
        request_id = request.get("id") if isinstance(request, dict) else None
        stop = isinstance(request, dict) and request.get("op") == wire.STOP
        reply = {"id": request_id, **({"ok": None} if stop else self.operations.answer(request))}
        if self.budget.cut:
            reply[wire.CUT] = self.budget.cut  # what Python-level prints dropped, for the output note
        return reply, stop

    def send(self, message):
        """Write one reply line; a result that cannot be encoded becomes an "unencodable" error."""
        self.fork_guard()
        try:
            line = wire.dumps(message)
        except BaseException as error:  # a student's __repr__ or list subclass may raise anything
            line = wire.dumps({"id": message.get("id"), "error": unencodable(error)})
        view = memoryview(line)
        while view:
            view = view[os.write(self.reply_fd, view) :]

    def fork_guard(self):
        """A process the student forked must never run the worker's own code: end it here."""
        if os.getpid() != self.main_pid:
            os._exit(0)


def student_main_module() -> dict:
    """Put a fresh module in place of __main__ and return its namespace, where the student's
    code runs (as in Jupyter, so dataclasses and `if __name__ == "__main__"` behave as expected)."""
    module = types.ModuleType("__main__")
    sys.modules["__main__"] = module
    return module.__dict__
