"""What the grader and a worker agree on: framing, operations, reply kinds, exit codes, file names.

Both sides import this module (the worker through its package, the grader as a library),
so each rule below is written once.

Framing: every message is one line of strict JSON (no NaN literals, ASCII only), at most
MAX_MESSAGE_BYTES long with its newline, on pipes of its own (never stdin or stdout,
which belong to the student's prints). A request is {"op": name, "id": n, ...fields}; its
reply is {"id": n, "ok": value} or {"id": n, "error": {"kind": kind, "message": text, ...}},
with CUT (how many characters of the student's prints were dropped) once anything was.

Values travel as plain data (`dumps`, `loads`; the rules of `encoding` and `decoding`):

    None, bool, int, str      as themselves
    float                     finite: a JSON number; nan/inf/-inf: {"$float": "nan"}
    list                      a JSON array
    tuple (and namedtuple)    {"$tuple": [...]}
    dict with str keys        a JSON object (unless it would look like a tag)
    any other dict            {"$map": [[key, value], ...]}
    set, frozenset            {"$set": [...]}, {"$frozenset": [...]}
    complex                   {"$complex": [re, im]}
    bytes, bytearray          {"$bytes": "<base64>"}            (decodes to bytes)
    Table                     {"$table": [[key, value], ...]}     (a function given by its values)
    numpy scalar              {"$scalar": {"dtype": "int64", "value": 3}}
    numpy array               {"$ndarray": {"dtype", "shape", "data": nested lists}}
    torch tensor              {"$tensor": {...the same...}}       (decodes to a numpy array)
    anything else             {"$opaque": {"type": "module.Class", "repr": "<truncated>"}}

Only the standard library is imported (numpy when an array is decoded).
"""

import json
import os

from .decoding import decode, loads
from .encoding import dumps, encode
from .values import MAX_DEPTH, MAX_MESSAGE_BYTES, Opaque, ProtocolError, Table

__all__ = [
    "MAX_DEPTH",
    "MAX_MESSAGE_BYTES",
    "Opaque",
    "ProtocolError",
    "Table",
    "decode",
    "dumps",
    "encode",
    "loads",
    "OPERATIONS",
    "STOP",
    "SETUP_OPERATIONS",
    "NOT_IN_A_BATCH",
    "ERROR_KINDS",
    "CUT",
    "WORKER_CRASHED",
    "is_file_name",
    "write_exit_record",
    "read_exit_record",
]

OPERATIONS = ("file", "program", "new", "call", "get", "set", "function", "exists", "seed", "batch")
"""The requests a worker answers, besides STOP."""

STOP = "stop"
"""The request that ends the worker (its reply's value is None)."""

SETUP_OPERATIONS = ("program", "file")
"""The operations that set a worker up (its files, then its program): the grader's `Worker.start`
sends them, never a session's request."""

NOT_IN_A_BATCH = ("batch", STOP, *SETUP_OPERATIONS)
"""The operations a batch may not hold: each of these changes what a batch runs in."""

ERROR_KINDS = ("student", "missing", "unencodable", "bad_request", "file", "internal")
"""The kinds of error reply: the student's code raised; no such class, function or attribute;
the result has no plain-data form or is too large; the grader asked for something malformed;
a submission file could not be written; the worker's own code failed."""

CUT = "cut"
"""The reply field that counts the characters of the student's prints dropped so far."""

WORKER_CRASHED = 70
"""The exit status of a worker whose own code failed (EX_SOFTWARE), as opposed to the student's exit."""


def is_file_name(name) -> bool:
    """Whether `name` may name a submission file in the working folder: a relative path of
    non-empty parts, none of them "." or ".."."""
    parts = name.split("/") if isinstance(name, str) else []
    return bool(parts) and not name.startswith("/") and not any(part in ("", ".", "..") for part in parts)


def write_exit_record(fd: int, status: int, usage) -> None:
    """Write on `fd` how the worker ended: its wait `status` and resource `usage` (from os.wait4)
    as one JSON line {"cpu_seconds", "max_rss_bytes", and "signal" or "exit_code"}."""
    record = {"cpu_seconds": usage.ru_utime + usage.ru_stime, "max_rss_bytes": usage.ru_maxrss * 1024}
    if os.WIFSIGNALED(status):
        record["signal"] = os.WTERMSIG(status)
    else:
        record["exit_code"] = os.waitstatus_to_exitcode(status)
    os.write(fd, json.dumps(record).encode() + b"\n")


def read_exit_record(fd: int) -> dict:
    """The record `write_exit_record` left on `fd` (read without blocking), or {} when there is
    none or it is not a JSON object."""
    os.set_blocking(fd, False)
    try:
        data = os.read(fd, 4096)
    except OSError:
        return {}
    try:
        record = json.loads(data.decode().strip() or "{}")
    except ValueError:
        return {}
    return record if isinstance(record, dict) else {}
