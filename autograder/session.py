"""What the hidden tests see of a notebook: its classes and functions, as plain data.

A hidden test never touches a student's objects directly. It asks a `Session` to
build an agent (`session.new("QLearning", ...)`) and gets an `Agent` handle whose
methods return plain data (numbers, strings, lists, tuples, dicts, arrays). Two
kinds of session give the same answers:

- `WorkerSession` talks to a sandboxed worker process (how this grader runs);
- `KernelSession` calls objects in the current interpreter (how plain nbgrader runs
  the same hidden tests inside the student's kernel, for comparison).
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from typing import Any, Callable, Sequence

from rlcourse.rl import RLAlgorithm

from . import protocol
from .sandbox import WorkerError


class Session(ABC):
    """The classes and functions of one notebook (a student's or the reference's)."""

    def new(self, class_name: str, **kwargs) -> Agent:
        """Build `class_name(**kwargs)` in the notebook and return a handle to it."""
        return Agent(self, self._request({"op": "new", "class": class_name, "kwargs": kwargs}))

    def function(self, name: str, *args, **kwargs) -> Any:
        """Call the notebook's function `name` and return its result as plain data."""
        return self._request({"op": "function", "name": name, "args": list(args), "kwargs": kwargs})

    def exists(self, name: str) -> str | None:
        """"class", "function" or "other" if the notebook defines `name`, else None."""
        return self._request({"op": "exists", "name": name})

    def seed(self, seed: int) -> None:
        """Seed the notebook's global generators (random, numpy, torch)."""
        self._request({"op": "seed", "seed": seed})

    def memo(self, key, compute: Callable[[], Any]) -> Any:
        """`compute()`, remembered under `key` where the session keeps a memo.

        A hidden test wraps what it asks the reference in this, with a key that holds
        every input (settings, script, seeds): the reference answers the same
        questions for every submission, so the grader computes them once.
        """
        return compute()

    @abstractmethod
    def _request(self, op: dict) -> Any:
        """Carry out one request (see `protocol`) and return its decoded value."""


class Agent:
    """A handle to an object that lives in a session."""

    def __init__(self, session: Session, handle: int):
        self.session = session
        self.handle = handle

    def op(self, method: str, *args, **kwargs) -> dict:
        """The request that calls `method(*args, **kwargs)` on the object."""
        return {"op": "call", "handle": self.handle, "method": method, "args": list(args), "kwargs": kwargs}

    def call(self, method: str, *args, **kwargs) -> Any:
        return self.session._request(self.op(method, *args, **kwargs))

    def calls(self, method: str, argument_lists: Sequence[Sequence]) -> list:
        """Call `method` once per argument list, in one round trip; return the results."""
        return self.session._request({"op": "batch", "ops": [self.op(method, *args) for args in argument_lists]})

    def get(self, attribute: str) -> Any:
        return self.session._request({"op": "get", "handle": self.handle, "attribute": attribute})


class RemoteAgent(RLAlgorithm):
    """An `Agent` handle dressed as an RLAlgorithm, so `rlcourse.simulate` (which runs
    in the grader, out of the student's reach) can drive it.

    Feedback has no answer, so it waits and travels with the next `get_action` in
    one round trip; `flush()` sends what is left after the last rollout. An error
    in feedback therefore surfaces at the next call, within the same part.
    """

    def __init__(self, agent: Agent):
        self.agent = agent
        self.waiting: list[dict] = []

    def get_action(self, state):
        ops = self.waiting + [self.agent.op("get_action", state)]
        self.waiting = []
        return self.agent.session._request({"op": "batch", "ops": ops})[-1]

    def incorporate_feedback(self, state, action, reward, next_state, is_end):
        self.waiting.append(self.agent.op("incorporate_feedback", state, action, reward, next_state, is_end))

    def flush(self) -> None:
        if self.waiting:
            ops, self.waiting = self.waiting, []
            self.agent.session._request({"op": "batch", "ops": ops})


class WorkerSession(Session):
    """A session backed by a sandboxed worker. Each request may take at most
    `timeout` seconds, and all of its requests together at most `budget` seconds
    (both set by the grader; the time the grader spends between requests, asking
    the reference for one, is not charged to the budget). A worker error is tagged
    with the session it came from, so the grader can tell the student's failures
    from the reference's."""

    def __init__(self, worker, memo: dict | None = None):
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
        except WorkerError as error:
            error.session = self
            raise
        finally:
            self.budget -= time.monotonic() - began


class KernelSession(Session):
    """A session over a namespace in this interpreter (plain nbgrader's way).

    Values still pass through the plain-data encoding, so that a hidden test sees
    exactly the types it would see from a worker.
    """

    def __init__(self, namespace: dict):
        self.namespace = namespace
        self.objects: list = []

    def _request(self, op: dict) -> Any:
        op = protocol.decode(protocol.encode(op))
        return protocol.decode(protocol.encode(self._carry_out(op)))

    def _carry_out(self, op: dict) -> Any:
        kind = op["op"]
        if kind == "batch":
            return [self._carry_out(inner) for inner in op["ops"]]
        if kind == "exists":
            value = self.namespace.get(op["name"])
            if value is None:
                return None
            return "class" if isinstance(value, type) else "function" if callable(value) else "other"
        if kind == "seed":
            import random

            import numpy
            import torch

            random.seed(op["seed"])
            numpy.random.seed(op["seed"])
            torch.manual_seed(op["seed"])
            return None
        if kind == "new":
            self.objects.append(self._lookup(op["class"])(**op["kwargs"]))
            return len(self.objects) - 1
        if kind == "function":
            return self._lookup(op["name"])(*op["args"], **op["kwargs"])
        target = self.objects[op["handle"]]
        if kind == "call":
            return getattr(target, op["method"])(*op["args"], **op["kwargs"])
        if kind == "get":
            for name in op["attribute"].split("."):
                target = getattr(target, name)
            return target
        raise ValueError(f"unknown request {kind!r}")

    def _lookup(self, name: str):
        if name not in self.namespace:
            raise NameError(f"{name} is not defined in the notebook")
        return self.namespace[name]
