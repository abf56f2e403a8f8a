"""The in-kernel session and a worker's give the same answers to the same requests.

A `KernelSession` performs the worker's own operations in this process (plain nbgrader's
way); a `WorkerSession` sends them to a sandboxed worker. For the same program and the
same requests, made through the public methods a hidden test uses, both give the same
values of the same types, and the same exceptions: type, status, message, origin, and the
student's cell, line and source line, or the failing request of a batch.
"""

from __future__ import annotations

import sys

import numpy
import pytest

from autograder.errors import StudentException, WorkerError
from autograder.replies import ANYTHING, FINITE_NUMBER, INTEGER, NOTHING
from autograder.sandbox import Limits, Worker
from autograder.session import Agent, KernelSession, WorkerSession

pytestmark = pytest.mark.timeout(120)

PROGRAM = [
    "import random\n"
    "import numpy\n"
    "\n"
    "class Counter:\n"
    "    def __init__(self, start=0):\n"
    "        self.total = start\n"
    "        self.inner = Inner()\n"
    "\n"
    "    def add(self, n=1):\n"
    "        self.total += n\n"
    "        return self.total\n"
    "\n"
    "    def divide(self, n):\n"
    "        return self.total / n\n"
    "\n"
    "    @property\n"
    "    def broken(self):\n"
    "        return self.no_such_field\n",
    "class Inner:\n"
    "    depth = 2\n"
    "\n"
    "class Unreadable(list):\n"
    "    def __iter__(self):\n"
    "        raise RuntimeError('not today')\n"
    "\n"
    "def double(x):\n"
    "    return 2 * x\n"
    "\n"
    "def several():\n"
    "    return (1, 2.5, 'three', [None, True], {'four': 4}, {5, 6}, numpy.arange(3.0), numpy.int64(7))\n"
    "\n"
    "def drawn():\n"
    "    return random.random(), float(numpy.random.rand())\n"
    "\n"
    "def recursive():\n"
    "    loop = []\n"
    "    loop.append(loop)\n"
    "    return loop\n"
    "\n"
    "def unreadable():\n"
    "    return Unreadable([1])\n"
    "\n"
    "LIMIT = 10\n",
]


@pytest.fixture
def kernel(monkeypatch, tmp_path) -> KernelSession:
    """An in-kernel session over a fresh namespace that has run PROGRAM as a worker runs it."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "path", list(sys.path))  # the program puts its folder first, as in Jupyter
    session = KernelSession({"__name__": "__main__"})
    assert session.operations.perform({"op": "program", "cells": PROGRAM})["cell_errors"] == []
    return session


@pytest.fixture
def worker(zygotes) -> WorkerSession:
    """A worker's session whose worker has run PROGRAM (each request given at most 30 s)."""
    with Worker(Limits(setup_seconds=60), preload=(), zygotes=zygotes) as running:
        assert running.start(PROGRAM).cell_errors == []
        session = WorkerSession(running)
        session.timeout = 30
        yield session


def outcome(action, session):
    """What `action(session)` gives: ("value", its type, its repr), or the exception's type and fields."""
    try:
        value = action(session)
    except StudentException as error:
        return (
            type(error),
            error.status,
            error.message,
            error.origin,
            error.type,
            error.detail,
            error.cell,
            error.line,
            error.code,
            error.index,
            error.results,
        )
    except (WorkerError, ValueError) as error:
        return type(error), getattr(error, "status", None), str(error), getattr(error, "origin", None)
    return "value", shape_of(value), repr(value)


def shape_of(value):
    """The types that make up `value`, nested as it is."""
    if isinstance(value, (list, tuple)):
        return type(value), [shape_of(item) for item in value]
    if isinstance(value, dict):
        return dict, {key: shape_of(item) for key, item in value.items()}
    return type(value), getattr(value, "dtype", None)


def counter(session, **kwargs) -> Agent:
    return session.new("Counter", **kwargs)


VALUES = {
    "a new object's handle": lambda s: counter(s).handle,
    "a method's result": lambda s: counter(s, start=5).call("add", 2, returns=INTEGER),
    "a dotted attribute": lambda s: counter(s).get("inner.depth", returns=INTEGER),
    "a function's result": lambda s: s.function("double", 21, returns=INTEGER),
    "values of many types": lambda s: s.function("several", returns=ANYTHING),
    "what names are": lambda s: [s.exists(name) for name in ("Counter", "double", "LIMIT", "nothing")],
    "seeded generators": lambda s: (s.seed(3), s.function("drawn", returns=ANYTHING)),
    "a batch": lambda s: counter(s).calls("add", [(1,), (2,), (3,)], returns=INTEGER),
    "a mixed batch": lambda s: s.batch(
        [(a := counter(s)).request("add", 4, returns=INTEGER), a.request("divide", 2, returns=FINITE_NUMBER)]
    ),
}

ERRORS = {
    "a student error with its cell and line": lambda s: counter(s).call("divide", 0, returns=FINITE_NUMBER),
    "a student error inside a property": lambda s: counter(s).get("broken", returns=ANYTHING),
    "a missing class": lambda s: s.new("Nowhere"),
    "a missing function": lambda s: s.function("nowhere", returns=ANYTHING),
    "a missing method": lambda s: counter(s).call("fly", returns=NOTHING),
    "a missing attribute": lambda s: counter(s).get("inner.height", returns=ANYTHING),
    "a value nested too deep": lambda s: s.function("recursive", returns=ANYTHING),
    "a value whose encoding raises": lambda s: s.function("unreadable", returns=ANYTHING),
    "a batch failing in the middle": lambda s: counter(s).calls("divide", [(1,), (0,), (2,)], returns=FINITE_NUMBER),
    "a request the notebook's side rejects": lambda s: Agent(s, 99).call("add", returns=INTEGER),
    "a reply its request refuses": lambda s: s.function("double", "x", returns=INTEGER),
}


def test_the_same_requests_give_the_same_values(kernel, worker):
    """Handles, results, attributes, names, seeded draws and batches: equal, and of the same types."""
    for name, action in VALUES.items():
        got = outcome(action, kernel)
        assert got[0] == "value", (name, got)
        assert got == outcome(action, worker), name


def test_the_same_requests_give_the_same_errors(kernel, worker):
    """Each error is the same exception, with the same status, message, origin and fields, in both."""
    for name, action in ERRORS.items():
        got = outcome(action, kernel)
        assert got[0] != "value", (name, got)
        assert got == outcome(action, worker), name


def test_a_student_error_says_its_cell_and_line(kernel):
    """The in-kernel session places a student's exception as a worker does: cell, line, source."""
    with pytest.raises(StudentException) as raised:
        counter(kernel).call("divide", 0, returns=FINITE_NUMBER)
    error = raised.value
    assert (error.status, error.type, error.cell, error.line, error.code) == (
        "error",
        "ZeroDivisionError",
        0,
        14,
        "return self.total / n",
    )
    assert error.message == ("ZeroDivisionError: division by zero (line 14 of code cell 1: `return self.total / n`)")
    assert error.origin == "student"


def test_a_batch_failing_in_the_middle_says_which_request_and_what_came_before(kernel):
    """The failing request's index and the results before it, as a worker's reply gives them."""
    with pytest.raises(StudentException) as raised:
        counter(kernel, start=6).calls("divide", [(1,), (2,), (0,), (3,)], returns=FINITE_NUMBER)
    assert (raised.value.index, raised.value.results) == (2, [6.0, 3.0])


def test_unencodable_and_missing_have_the_workers_statuses(kernel):
    """A missing name is "missing"; a value with no plain-data form is an "error" that says so."""
    with pytest.raises(StudentException) as missing:
        kernel.new("Nowhere")
    assert (missing.value.status, missing.value.message) == ("missing", "Nowhere is not defined")
    with pytest.raises(StudentException) as unreadable:
        kernel.function("unreadable", returns=ANYTHING)
    assert unreadable.value.status == "error"
    assert unreadable.value.message == "the code returned a value the grader cannot read: RuntimeError: not today"


def test_values_come_back_as_a_worker_gives_them(kernel):
    """Through the wire encoding: a set stays a set, a numpy array an array, a tuple a tuple."""
    values = kernel.function("several", returns=ANYTHING)
    assert values[:6] == (1, 2.5, "three", [None, True], {"four": 4}, {5, 6})
    assert isinstance(values[6], numpy.ndarray) and values[6].tolist() == [0.0, 1.0, 2.0]
    assert values[7] == 7 and isinstance(values[7], numpy.int64)
