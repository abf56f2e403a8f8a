"""What the hidden tests see of a notebook: its classes and functions, as plain data.

A hidden test never touches a student's objects directly. It asks a `Session` to
build an agent (`session.new("QLearning", ...)`) and gets an `Agent` handle whose
methods return plain data (numbers, strings, lists, tuples, dicts, arrays). Two
kinds of session give the same answers:

- `WorkerSession` talks to a sandboxed worker process (how this grader runs);
- `KernelSession` performs the worker's own operations (`sandbox_worker.operations`) on
  a namespace of the current interpreter (how plain nbgrader runs the same hidden tests
  inside the student's kernel, for comparison), with the same values and the same errors.

A reply is data from an adversary (student code can answer requests in the worker's
place), so each call states what it must return and the session checks the reply
before the hidden test sees it:

    chosen = agent.calls("get_action", [(state,)] * 1000, returns=valid_action(mdp.actions(state)))

is exactly 1000 valid actions, or the part is "error" with a message saying what came
back ("a batch of 1000 get_action calls came back with 0 results").
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any, Callable, Sequence

from sandbox_worker import wire
from sandbox_worker.failures import unencodable
from sandbox_worker.operations import Operations

from . import error_reports
from .errors import BadReply
from .replies import INTEGER, NOTHING, Returns, one_of, shown

# What `exists` may answer, besides None.
KINDS_OF_NAME = one_of(("class", "function", "other"), 'None, "class", "function" or "other"')


@dataclass(frozen=True)
class Request:
    """One request to a session and what its reply must be (see `replies`).

    op: the request itself (see `wire`); text: the request as a message shows it,
    where that is not the call `op` makes (see `describe`).
    """

    op: dict
    returns: Returns
    text: str | None = None

    def describe(self) -> str:
        """The request as a message shows it, e.g. "get_action(3)" (worked out only for a
        message: a batch of a thousand requests need not show each one)."""
        if self.text is not None:
            return self.text
        return describe_call(
            self.op.get("method") or self.op.get("name"), self.op.get("args", ()), self.op.get("kwargs")
        )


class Session(ABC):
    """The classes and functions of one notebook (a student's or the reference's).

    Every reply is checked against its request before a hidden test sees it (a batch
    answers with exactly one result per request, each of the kind its request states);
    a reply that is not is a `BadReply` whose origin is this session's.

    origin: whose notebook it is, "student" or "reference" (see errors.WorkerError).
    """

    def __init__(self, origin: str = "student"):
        self.origin = origin
        self.handles: set[int] = set()  # every handle `new` has answered so far

    def new(self, class_name: str, **kwargs) -> Agent:
        """Build `class_name(**kwargs)` in the notebook and return a handle to it (an
        integer the session has not answered before)."""
        handle = self._request({"op": "new", "class": class_name, "kwargs": kwargs})
        if not INTEGER.accepts(handle) or handle in self.handles:
            raise self.bad_reply(
                f"building {class_name} answered the handle {shown(handle)}, "
                "which is not a new object's (an integer not handed out before)"
            )
        self.handles.add(handle)
        return Agent(self, handle)

    def function(self, name: str, *args, returns: Returns, **kwargs) -> Any:
        """Call the notebook's function `name`; its result, as plain data, which `returns` accepts."""
        return self.answer(Request({"op": "function", "name": name, "args": list(args), "kwargs": kwargs}, returns))

    def exists(self, name: str) -> str | None:
        """ "class", "function" or "other" if the notebook defines `name`, else None."""
        kind = self._request({"op": "exists", "name": name})
        if kind is not None and not KINDS_OF_NAME.accepts(kind):
            raise self.bad_reply(
                f"asked whether {name} is defined, the notebook answered {shown(kind)}, "
                f"which is not {KINDS_OF_NAME.what}"
            )
        return kind

    def seed(self, seed: int) -> None:
        """Seed the notebook's global generators (random, numpy, torch)."""
        self.answer(Request({"op": "seed", "seed": seed}, NOTHING, f"seeding the generators with {seed}"))

    def answer(self, request: Request) -> Any:
        """Carry out one request; its reply, checked against `request.returns`."""
        return self.checked(request, self._request(request.op))

    def batch(self, requests: Sequence[Request]) -> list:
        """Carry out `requests` in one round trip; their replies, one per request, each
        checked against its request's `returns`."""
        replies = self._request({"op": "batch", "ops": [request.op for request in requests]})
        if not isinstance(replies, list) or len(replies) != len(requests):
            got = (
                f"{len(replies)} result{'' if len(replies) == 1 else 's'}"
                if isinstance(replies, list)
                else shown(replies)
            )
            raise self.bad_reply(f"a batch of {describe_batch(requests)} came back with {got}")
        return [self.checked(request, reply) for request, reply in zip(requests, replies)]

    def checked(self, request: Request, reply: Any) -> Any:
        """`reply`, if `request.returns` accepts it; else a BadReply saying what came back."""
        if not request.returns.accepts(reply):
            raise self.bad_reply(f"{request.describe()} returned {shown(reply)}, which is not {request.returns.what}")
        return reply

    def bad_reply(self, message: str) -> BadReply:
        return BadReply(message, origin=self.origin)

    def memo(self, key, compute: Callable[[], Any]) -> Any:
        """`compute()`, remembered under `key` where the session keeps a memo.

        A hidden test wraps what it asks the reference in this, with a key that holds
        every input (settings, script, seeds): the reference answers the same
        questions for every submission, so the grader computes them once.
        """
        return compute()

    @abstractmethod
    def _request(self, op: dict) -> Any:
        """Carry out one request (see `wire`) and return its decoded value, unchecked.

        The one private hook: a kind of session says here how it reaches its notebook. The
        public methods above build every request, so no hidden test sees the wire format.
        Raises what `Worker.request` raises: StudentException for the notebook's error,
        ValueError for a request the notebook's side rejects.
        """


def describe_call(name: str, args: Sequence, kwargs: dict | None = None) -> str:
    """A call as a message shows it: "get_action(3)", with long arguments cut."""
    shown_args = [shown(a) for a in args] + [f"{k}={shown(v)}" for k, v in (kwargs or {}).items()]
    return f"{name}({', '.join(shown_args)})"


def describe_batch(requests: Sequence[Request]) -> str:
    """ "1000 get_action calls", or "37 calls (incorporate_feedback, get_parameters)"."""
    names = list(dict.fromkeys(request.op.get("method") or request.op.get("op") for request in requests))
    if len(names) == 1:
        return f"{len(requests)} {names[0]} calls"
    return f"{len(requests)} calls ({', '.join(map(str, names[:4]))}{', ...' if len(names) > 4 else ''})"


class Agent:
    """A handle to an object that lives in a session. Each call states what it must
    return (`returns`, see `replies`); the session checks the reply before it is seen."""

    def __init__(self, session: Session, handle: int):
        self.session = session
        self.handle = handle

    def request(self, method: str, *args, returns: Returns, **kwargs) -> Request:
        """The request that calls `method(*args, **kwargs)` on the object, for `Session.batch`."""
        return Request(
            {"op": "call", "handle": self.handle, "method": method, "args": list(args), "kwargs": kwargs}, returns
        )

    def call(self, method: str, *args, returns: Returns, **kwargs) -> Any:
        """`method(*args, **kwargs)` on the object; its result, which `returns` accepts."""
        return self.session.answer(self.request(method, *args, returns=returns, **kwargs))

    def calls(self, method: str, argument_lists: Sequence[Sequence], *, returns: Returns) -> list:
        """Call `method` once per argument list, in one round trip; exactly one result
        per argument list, each accepted by `returns`."""
        return self.session.batch([self.request(method, *args, returns=returns) for args in argument_lists])

    def get(self, attribute: str, *, returns: Returns) -> Any:
        """The object's (dotted) `attribute`, which `returns` accepts."""
        op = {"op": "get", "handle": self.handle, "attribute": attribute}
        return self.session.answer(Request(op, returns, f"the attribute {attribute}"))


class WorkerSession(Session):
    """A session backed by a sandboxed worker. Each request may take at most
    `timeout` seconds, and all of its requests together at most `budget` seconds
    (both set by the grader; the time the grader spends between requests, asking
    the reference for one, is not charged to the budget). Its origin is its worker's,
    so that its worker's errors and its bad replies carry the same origin."""

    def __init__(self, worker, memo: dict | None = None):
        super().__init__(worker.origin)
        self.worker = worker
        self.budget = float("inf")
        self.timeout = float("inf")
        self._memo = memo

    def memo(self, key, compute):
        if self._memo is None:
            return compute()
        if key not in self._memo:
            self._memo[key] = compute()
        return self._memo[key]

    def _request(self, op: dict) -> Any:
        timeout = min(self.timeout, self.budget)
        began = time.monotonic()
        try:
            return self.worker.request(op, timeout=max(timeout, 0.001))
        finally:
            self.budget -= time.monotonic() - began


class KernelSession(Session):
    """A session over a namespace in this interpreter (plain nbgrader's way).

    It performs each request with the worker's own `Operations` on `namespace`, and both
    the request and the reply pass through the wire encoding, so that a hidden test sees
    exactly the values a worker would give, and an error reply becomes exactly the
    exception a `WorkerSession` raises for it (see error_reports.error_for).

    seed: what `operations` seeds the generators with before a program it runs.
    """

    def __init__(self, namespace: dict, origin: str = "student", seed: int = 0):
        super().__init__(origin)
        self.operations = Operations(namespace, seed)

    def _request(self, op: dict) -> Any:
        request = wire.loads(wire.dumps(op))  # raises wire.ProtocolError, as Worker.request does
        reply = self._reply(request)
        if "ok" in reply:
            return reply["ok"]
        raise error_reports.error_for(reply["error"], request, len(self.operations.cells or ()), self.origin)

    def _reply(self, request: dict) -> dict:
        """The reply a worker would send, as the grader reads it: {"ok": value} or {"error": details};
        one that cannot be encoded is an "unencodable" error, as in a worker."""
        try:
            line = wire.dumps(self.operations.answer(request))
        except Exception as error:  # a student's __repr__ or list subclass may raise anything
            line = wire.dumps({"error": unencodable(error)})
        return wire.loads(line)
