"""error_reports.error_for: an error reply becomes the exception it stands for, its fields checked.

A worker's session and the in-kernel one both raise through it, so each kind of reply
(`wire.ERROR_KINDS`) is checked here once, with a forger's fields among the honest ones.
"""

from __future__ import annotations

import pytest

from autograder.error_reports import error_for
from autograder.errors import StudentException, WorkerError
from sandbox_worker import wire

BATCH = {"op": "batch", "ops": [{"op": "call", "handle": 1, "method": "add"}] * 3}
CALL = {"op": "call", "handle": 1, "method": "add"}


def test_each_kind_of_error_reply_is_its_own_exception():
    """Status and message of each kind, with the origin of the session that got the reply."""
    expected = {
        "missing": (StudentException, "missing", "Nowhere is not defined"),
        "unencodable": (StudentException, "error", "the code returned a value the grader cannot read: too big"),
        "internal": (StudentException, "error", "the worker could not handle the request: KeyError: 'x'"),
        "file": (WorkerError, "error", "the submission's files could not be put in the worker's folder: a: full"),
    }
    messages = {
        "missing": "Nowhere is not defined",
        "unencodable": "too big",
        "internal": "KeyError: 'x'",
        "file": "a: full",
    }
    for kind, (kind_of_error, status, message) in expected.items():
        error = error_for({"kind": kind, "message": messages[kind]}, CALL, 2, "reference")
        assert (type(error), error.status, error.message) == (kind_of_error, status, message), kind
        assert error.origin == "reference", kind
    rejected = error_for({"kind": "bad_request", "message": "no object has handle 9"}, CALL, 2, "student")
    assert type(rejected) is ValueError and str(rejected) == "the worker rejected the request: no object has handle 9"
    assert set(expected) | {"student", "bad_request"} == set(wire.ERROR_KINDS)


def test_a_student_error_says_where_it_happened_when_the_place_is_real():
    """Cell and line are kept when they name a line of the program, dropped when they cannot."""
    details = {
        "kind": "student",
        "message": "division by zero",
        "type": "ZeroDivisionError",
        "cell": 1,
        "line": 3,
        "code": "return 1 / 0",
    }
    error = error_for(details, CALL, 2, "student")
    assert (error.status, error.type, error.detail, error.cell, error.line, error.code) == (
        "error",
        "ZeroDivisionError",
        "division by zero",
        1,
        3,
        "return 1 / 0",
    )
    assert error.message == "ZeroDivisionError: division by zero (line 3 of code cell 2: `return 1 / 0`)"
    for forged in ({"cell": 2}, {"cell": True}, {"line": 0}, {"line": "3"}):
        error = error_for({**details, **forged}, CALL, 2, "student")
        assert error.message == "ZeroDivisionError: division by zero" and error.code is None, forged
    assert error_for({**details, "memory": True}, CALL, 2, "student").status == "memory"


def test_a_failing_batch_says_which_request_only_when_it_fits_the_batch():
    """index and results come through for a batch when they fit it, and never for a single request."""
    details = {"kind": "missing", "message": "fly is not a method", "index": 1, "results": [5]}
    error = error_for(details, BATCH, 2, "student")
    assert (error.index, error.results) == (1, [5])
    single = error_for(details, CALL, 2, "student")
    assert (single.index, single.results) == (None, None)
    assert error_for({**details, "index": 3}, BATCH, 2, "student").index is None
    assert error_for({**details, "results": [5, 6]}, BATCH, 2, "student").results is None


def test_an_unknown_kind_is_refused():
    """The caller checks the kind first (a worker's reply of no known kind is malformed); a kind
    outside wire.ERROR_KINDS that reaches error_for anyway is a ValueError raised, not returned."""
    with pytest.raises(ValueError, match="is not one of"):
        error_for({"kind": "made_up", "message": "hello"}, CALL, 2, "student")
