"""sandbox_worker.operations: the worker's operations, driven in this process on a small namespace.

`Operations` needs no pipes and no sandbox; each test checks the values and the error
kinds (`wire.ERROR_KINDS`) that a worker's replies carry, and the last one that a real
worker answers the same requests alike.
"""

from __future__ import annotations

import subprocess
import sys

import pytest

from autograder.errors import StudentException
from autograder.sandbox import Limits, Worker
from sandbox_worker import wire
from sandbox_worker.failures import Failure
from sandbox_worker.operations import Operations

pytestmark = pytest.mark.timeout(120)

PROGRAM = [
    "import math\n"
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
    "class Inner:\n    depth = 2\n\ndef double(x):\n    return 2 * x\n\nLIMIT = 10\n",
]


@pytest.fixture
def operations(monkeypatch, tmp_path):
    """Operations on a fresh namespace that has run PROGRAM (in a working folder of its own)."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "path", list(sys.path))  # the program puts its folder first, as in Jupyter
    ops = Operations({"__name__": "__main__"}, seed=0)
    assert ops.perform({"op": "program", "cells": PROGRAM})["cell_errors"] == []
    return ops


def failure_of(operations, request) -> dict:
    """The error part of the reply to `request` (which must fail)."""
    with pytest.raises(Failure) as caught:
        operations.perform(request)
    return caught.value.details


def test_new_call_get_and_set(operations):
    """`new` gives handles from 1 up; `call`, `get` (dotted) and `set` act on the object;
    `keep` gives the result a handle of its own."""
    counter = operations.perform({"op": "new", "class": "Counter", "kwargs": {"start": 5}})
    assert counter == 1
    assert operations.perform({"op": "call", "handle": counter, "method": "add", "args": [2]}) == 7
    assert operations.perform({"op": "get", "handle": counter, "attribute": "total"}) == 7
    assert operations.perform({"op": "get", "handle": counter, "attribute": "inner.depth"}) == 2
    assert operations.perform({"op": "set", "handle": counter, "attribute": "total", "value": 10}) is None
    assert operations.perform({"op": "call", "handle": counter, "method": "add"}) == 11
    assert operations.perform({"op": "set", "handle": counter, "attribute": "inner.depth", "value": 3}) is None
    inner = operations.perform({"op": "get", "handle": counter, "attribute": "inner", "keep": True})
    assert inner == 2 and operations.perform({"op": "get", "handle": inner, "attribute": "depth"}) == 3


def test_function_and_exists(operations):
    """`function` calls a function of the namespace; `exists` says what a name is, or None."""
    assert operations.perform({"op": "function", "name": "double", "args": [21]}) == 42
    kept = operations.perform({"op": "function", "name": "double", "args": [[1]], "keep": True})
    assert operations.perform({"op": "call", "handle": kept, "method": "count", "args": [1]}) == 2
    answers = {
        name: operations.perform({"op": "exists", "name": name})
        for name in ("Counter", "double", "LIMIT", "math", "nothing")
    }
    assert answers == {"Counter": "class", "double": "function", "LIMIT": "other", "math": "other", "nothing": None}


def test_missing_names_are_missing(operations):
    """A class, function, method or attribute that is not there is "missing", with its name;
    an AttributeError raised inside student code is the student's own error."""
    counter = operations.perform({"op": "new", "class": "Counter"})
    cases = [
        ({"op": "new", "class": "Nowhere"}, "Nowhere is not defined"),
        ({"op": "new", "class": "double"}, "double is not a class"),
        ({"op": "function", "name": "LIMIT"}, "LIMIT is not a function"),
        ({"op": "function", "name": "nowhere"}, "nowhere is not defined"),
        ({"op": "call", "handle": counter, "method": "subtract"}, "Counter has no attribute subtract"),
        ({"op": "call", "handle": counter, "method": "total"}, "total is not a method"),
        ({"op": "get", "handle": counter, "attribute": "inner.width"}, "Counter has no attribute inner.width"),
    ]
    for request, message in cases:
        assert failure_of(operations, request) == {"kind": "missing", "message": message}, request
    broken = failure_of(operations, {"op": "get", "handle": counter, "attribute": "broken"})
    assert broken["kind"] == "student" and broken["type"] == "AttributeError" and broken["cell"] == 0


def test_student_errors_say_what_and_where(operations):
    """An exception from student code is "student", with its type, message, cell, line and source line."""
    counter = operations.perform({"op": "new", "class": "Counter"})
    details = failure_of(operations, {"op": "call", "handle": counter, "method": "divide", "args": [0]})
    assert details == {
        "kind": "student",
        "message": "division by zero",
        "type": "ZeroDivisionError",
        "cell": 0,
        "line": 13,
        "code": "return self.total / n",
        "memory": False,
    }


def test_a_batch_stops_at_its_first_failure_and_says_where(operations):
    """A batch answers with the list of results; the first failure stops it, with its index
    and the results before it, and the requests after it do not run."""
    counter = operations.perform({"op": "new", "class": "Counter"})
    add = {"op": "call", "handle": counter, "method": "add", "args": [1]}
    assert operations.perform({"op": "batch", "ops": [add, add, {"op": "exists", "name": "double"}]}) == [
        1,
        2,
        "function",
    ]
    divide = {"op": "call", "handle": counter, "method": "divide", "args": [0]}
    details = failure_of(operations, {"op": "batch", "ops": [add, divide, add]})
    assert details["kind"] == "student" and details["type"] == "ZeroDivisionError"
    assert details["index"] == 1 and details["results"] == [3]
    assert operations.perform({"op": "get", "handle": counter, "attribute": "total"}) == 3
    missing = failure_of(operations, {"op": "batch", "ops": [add, {"op": "new", "class": "Nowhere"}]})
    assert missing == {"kind": "missing", "message": "Nowhere is not defined", "index": 1, "results": [4]}


def test_a_batch_holds_no_batch_stop_program_or_file(operations):
    """Each operation of wire.NOT_IN_A_BATCH, and a request that is not a dict, is refused where it stands."""
    for op in wire.NOT_IN_A_BATCH:
        details = failure_of(operations, {"op": "batch", "ops": [{"op": "exists", "name": "x"}, {"op": op}]})
        assert details == {
            "kind": "bad_request",
            "message": "request 1 of the batch is not allowed in a batch",
            "index": 1,
        }
    assert failure_of(operations, {"op": "batch", "ops": [3]})["index"] == 0
    assert failure_of(operations, {"op": "batch", "ops": "exists"})["message"] == "ops must be a list"


def test_malformed_requests_are_bad_requests(operations):
    """Unknown operations, handles, argument lists and seeds are "bad_request", never a crash."""
    counter = operations.perform({"op": "new", "class": "Counter"})
    cases = [
        ({"op": "fly"}, "unknown request {'op': 'fly'}"),
        ("new", "unknown request new"),
        ({"op": "call", "handle": 99, "method": "add"}, "no object has handle 99"),
        ({"op": "call", "handle": True, "method": "add"}, "no object has handle True"),
        ({"op": "call", "handle": counter, "method": ""}, "method must be a non-empty string"),
        ({"op": "call", "handle": counter, "method": "add", "args": 1}, "args must be a list"),
        (
            {"op": "call", "handle": counter, "method": "add", "kwargs": {1: 2}},
            "kwargs must be a dict with string keys",
        ),
        ({"op": "seed", "seed": "1"}, "seed must be an int"),
        ({"op": "seed", "seed": True}, "seed must be an int"),
        ({"op": "program", "cells": []}, "the program has already run"),
        ({"op": "file", "name": "a.txt", "data": b""}, "files come before the program"),
    ]
    for request, message in cases:
        assert failure_of(operations, request) == {"kind": "bad_request", "message": message}, request
    assert operations.perform({"op": "seed", "seed": 3}) is None


def test_the_program_runs_every_cell_and_records_the_ones_that_raise(monkeypatch, tmp_path):
    """Each cell runs in the one namespace; a cell that raises (or does not compile) is
    recorded with its index, type and message and line, and the next one runs."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "path", list(sys.path))
    namespace = {}
    cells = ["x = 1", "1 / 0", "def f(:", "y = x + 1"]
    report = Operations(namespace, seed=0).perform({"op": "program", "cells": cells})
    errors = report["cell_errors"]
    assert errors[0] == (1, "ZeroDivisionError", "division by zero (line 1)")
    assert errors[1][:2] == (2, "SyntaxError") and len(errors) == 2
    assert namespace["y"] == 2 and report["seconds"] >= 0


def test_files_come_before_the_program(monkeypatch, tmp_path):
    """`file` writes or appends bytes under the working folder, folders included; a name
    against the file-name rule, or content that is not bytes, is refused."""
    monkeypatch.chdir(tmp_path)
    ops = Operations({}, seed=0)
    assert ops.perform({"op": "file", "name": "data/table.csv", "data": b"a,b\n"}) is None
    assert ops.perform({"op": "file", "name": "data/table.csv", "data": b"1,2\n", "append": True}) is None
    assert (tmp_path / "data" / "table.csv").read_bytes() == b"a,b\n1,2\n"
    for name in ("/etc/passwd", "../up.txt", "a//b", "./a", "", None):
        assert not wire.is_file_name(name)
        assert failure_of(ops, {"op": "file", "name": name, "data": b""})["kind"] == "bad_request", name
    not_bytes = failure_of(ops, {"op": "file", "name": "a.txt", "data": "text"})
    assert not_bytes == {"kind": "bad_request", "message": "the content of a.txt must be bytes"}


def test_every_call_into_student_code_is_followed_by_the_hook(operations):
    """after_student_code runs after each call into student code, also when it raised."""
    calls = []
    ops = Operations(operations.namespace, seed=0, after_student_code=lambda: calls.append(1))
    counter = ops.perform({"op": "new", "class": "Counter"})
    ops.perform({"op": "call", "handle": counter, "method": "add"})
    with pytest.raises(Failure):
        ops.perform({"op": "call", "handle": counter, "method": "divide", "args": [0]})
    assert len(calls) == 5  # new; getattr and call of add; getattr and call of divide


def test_importing_the_worker_package_changes_nothing():
    """Importing the server and the operations neither replaces __main__ nor imports a
    library outside the standard one (the package is found as the worker finds it: -I)."""
    check = (
        "import sys\n"
        "main = sys.modules['__main__']\n"
        "import sandbox_worker.server, sandbox_worker.operations, sandbox_worker.zygote\n"
        "assert sys.modules['__main__'] is main\n"
        "assert not {'numpy', 'torch', 'matplotlib', 'autograder'} & set(sys.modules), sorted(sys.modules)\n"
    )
    done = subprocess.run(
        [sys.executable, "-I", "-B", "-c", check], capture_output=True, text=True, timeout=60, cwd="/"
    )
    assert done.returncode == 0, done.stderr


def test_a_worker_answers_the_same_requests_alike(operations, zygotes):
    """The same requests, in a real worker: the same values, and each error kind the
    status the grader gives it ("student": error, "missing": missing, "bad_request": ValueError)."""
    requests = [
        {"op": "new", "class": "Counter", "kwargs": {"start": 5}},
        {"op": "call", "handle": 1, "method": "add", "args": [2]},
        {"op": "get", "handle": 1, "attribute": "inner.depth"},
        {"op": "function", "name": "double", "args": [21]},
        {"op": "exists", "name": "LIMIT"},
        {"op": "batch", "ops": [{"op": "call", "handle": 1, "method": "add"}, {"op": "exists", "name": "x"}]},
        {"op": "call", "handle": 1, "method": "divide", "args": [0]},
        {"op": "new", "class": "Nowhere"},
        {"op": "call", "handle": 7, "method": "add"},
    ]
    statuses = {"student": "error", "missing": "missing", "bad_request": ValueError}
    with Worker(Limits(setup_seconds=60), preload=(), zygotes=zygotes) as worker:
        assert worker.start(PROGRAM).cell_errors == []
        for request in requests:
            try:
                expected = wire.loads(wire.dumps(operations.perform(request)))
            except Failure as failure:
                expected = statuses[failure.details["kind"]]
            try:
                answer = worker.request(request, timeout=30)
            except StudentException as error:
                answer = error.status
            except ValueError:
                answer = ValueError
            assert answer == expected, request
