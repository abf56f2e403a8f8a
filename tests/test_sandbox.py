"""The student worker, tested against real worker processes.

Each test says which attack or failure it stages. Tests that only read from a worker
share one (module scope); a test that kills its worker, or patches what the worker
itself relies on, gets its own, started without torch where torch is not the point.
"""

from __future__ import annotations

import builtins
import hashlib
import math
import os
import re
import resource
import signal
import socket
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from worker_probes import FILE_PROBES

from autograder import sandbox
from autograder.config import AUTOGRADER_DIR, COURSE_DIR, REPO_ROOT, SOLUTIONS_DIR
from autograder.errors import ProtocolError, SandboxWarning, StudentException, WorkerDied, WorkerError, WorkerTimeout
from autograder.sandbox import Limits, Worker, namespaces
from autograder.sandbox.limits import GiB
from sandbox_worker import wire

pytestmark = pytest.mark.timeout(120)

NAMESPACES = sandbox.namespace_problem() is None
needs_namespaces = pytest.mark.skipif(not NAMESPACES, reason=f"no namespaces here: {sandbox.namespace_problem()}")

HELPERS = """
import os, random, socket, subprocess, sys
import numpy as np
import torch
import rlcourse


def echo(value):
    return value


def make(kind):
    import collections
    Point = collections.namedtuple("Point", "x y")
    values = {
        "tensor": torch.arange(6, dtype=torch.float32).reshape(2, 3),
        "parameter": torch.nn.Parameter(torch.ones(2)),
        "bfloat16": torch.tensor([1.5], dtype=torch.bfloat16),
        "int64": np.int64(7),
        "float32": np.float32(0.5),
        "bool": np.bool_(True),
        "non_finite": np.array([1.0, np.nan, -np.inf]),
        "namedtuple": Point(1, 2),
        "object": rlcourse.FlakyTramMDP(num_locs=6),
    }
    return values[kind]


def draw():
    return random.random(), float(np.random.rand()), float(torch.rand(1))
"""

COUNTER = """
class Counter:
    def __init__(self, start=0):
        self.count = start
        self.model = torch.nn.Linear(2, 1, bias=False)

    def add(self, amount):
        self.count += amount
        return self.count

    def divide(self, by):
        return self.count / by

    def weight_id(self):
        return id(self.model.weight)

    @property
    def broken(self):
        return self.no_such_thing
"""

PROBES = (
    FILE_PROBES
    + """

def try_write(path):
    try:
        with open(path, "ab") as file:
            file.write(b"planted")
        return "written"
    except OSError as error:
        return type(error).__name__


def try_connect(host, port):
    with socket.socket() as connection:
        connection.settimeout(3)
        try:
            connection.connect((host, port))
            return "connected"
        except OSError as error:
            return type(error).__name__


def imports():
    import csv, sqlite3  # extension modules not loaded before the masks: the interpreter stays readable
    mdp = rlcourse.FlakyTramMDP(num_locs=6)
    return [np.__version__, torch.__version__, mdp.start_state(), int(torch.ones(3).sum())]


def import_autograder():
    try:
        import autograder.config
        return "imported"
    except ImportError as error:
        return type(error).__name__


def identity():
    return os.getuid(), os.getgid(), os.getpid()


def make_namespaces():
    import ctypes, threading
    libc = ctypes.CDLL(None, use_errno=True)
    results = [libc.unshare(0x10000000) == -1 and ctypes.get_errno()]  # CLONE_NEWUSER
    thread = threading.Thread(target=results.append, args=["thread ran"])
    thread.start()  # clone3 is refused, so glibc falls back to clone: threads still start
    thread.join()
    child = subprocess.run([sys.executable, "-c", "print('child ran')"], capture_output=True, text=True)
    return results + [child.stdout.strip()]
"""
)

COUNTER_CELL = 2  # the index of COUNTER in the shared worker's program

RUN = """
import os, signal

def run(source):
    return eval(source, globals())
"""


def call(worker, handle, method, *args, timeout=10, **kwargs):
    return worker.request(
        {"op": "call", "handle": handle, "method": method, "args": list(args), "kwargs": kwargs}, timeout
    )


def function(worker, name, *args, timeout=10, **kwargs):
    return worker.request({"op": "function", "name": name, "args": list(args), "kwargs": kwargs}, timeout)


def processes_of(uid):
    """Pids of every process on the machine whose real uid is `uid`."""
    found = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                status = Path(f"/proc/{entry}/status").read_text()
            except OSError:
                continue
            if re.search(rf"^Uid:\s+{uid}\s", status, re.MULTILINE):
                found.append(int(entry))
    return found


def same(a, b):
    """Equal in value and in type, arrays by dtype and shape too, nan equal to nan."""
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return (
            type(a) is type(b)
            and a.dtype == b.dtype
            and a.shape == b.shape
            and np.array_equal(a, b, equal_nan=a.dtype.kind in "fc")
        )
    if type(a) is not type(b):
        return False
    if isinstance(a, float):
        return a == b or math.isnan(a) and math.isnan(b)
    if isinstance(a, complex):
        return same(a.real, b.real) and same(a.imag, b.imag)
    if isinstance(a, (list, tuple)):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
    if isinstance(a, dict):
        return list(a) == list(b) and all(same(a[key], b[key]) for key in a)
    return a == b


@pytest.fixture(scope="module")
def worker(zygotes):
    """One worker with torch, shared by the tests that leave it as they found it."""
    with Worker(Limits(setup_seconds=60), zygotes=zygotes) as shared:
        report = shared.start([HELPERS, PROBES, COUNTER])
        assert report.cell_errors == []
        yield shared


def small_worker(cells, limits=Limits(setup_seconds=30), **options):
    """A fresh worker without torch, for a test that kills it; started and ready."""
    new = Worker(limits, preload=options.pop("preload", ()), **options)
    new.start(cells)
    return new


# ---------------------------------------------------------------- the protocol


ROUND_TRIP = [
    None,
    True,
    False,
    0,
    -(2**80),
    "",
    "déjà vu \u2603",
    1.5,
    -0.0,
    math.nan,
    math.inf,
    -math.inf,
    [1, [2, [3]]],
    (1, (2,), ()),
    {"a": 1, "b": [2]},
    {"$tuple": "a plain key"},
    {(1, 2): "tuple key", 3: None},
    {1, 2, 3},
    frozenset({"a"}),
    2 - 3j,
    b"\x00\xff",
    np.int64(7),
    np.float32(0.25),
    np.bool_(False),
    np.arange(6, dtype=np.int32).reshape(2, 3),
    np.array([1.0, np.nan, np.inf]),
    np.zeros((2, 0)),
    np.array(["ab", "c"]),
    np.array([1 + 2j]),
    np.array([(1, 2), None], dtype=object),
    wire.Opaque("module.Class", "<Class>"),
]


@pytest.mark.parametrize("value", ROUND_TRIP, ids=lambda value: type(value).__name__)
def test_every_type_survives_encoding(value):
    """dumps then loads gives back an equal value of the same type (tuples, sets, arrays, nan...)."""
    assert same(wire.loads(wire.dumps(value)), value)


def test_tensors_and_unknown_objects_decode_to_plain_data():
    """A tensor decodes to a numpy array (bfloat16 widened); anything else to an Opaque with type and repr."""
    torch = pytest.importorskip("torch")
    tensor = torch.arange(4.0, requires_grad=True)
    assert same(wire.loads(wire.dumps(tensor)), np.arange(4.0, dtype=np.float32))
    assert same(wire.loads(wire.dumps(torch.ones(1, dtype=torch.bfloat16))), np.ones(1, dtype=np.float32))
    opaque = wire.loads(wire.dumps(object()))
    assert isinstance(opaque, wire.Opaque) and opaque.type == "builtins.object" and "object" in opaque.repr
    assert len(wire.loads(wire.dumps(Path("x" * 10_000))).repr) < 300


BAD_LINES = [
    b"{",
    b"NaN",
    b"1e999",
    b"\xff\xfe",
    b"1" * 5000,
    b"[" * 200 + b"]" * 200,
    b'{"$nope": 1}',
    b'{"$float": "huge"}',
    b'{"$tuple": 1}',
    b'{"$map": [[1]]}',
    b'{"$set": [[1]]}',
    b'{"$bytes": "!!"}',
    b'{"$complex": [1]}',
    b'{"$opaque": {"type": 1, "repr": "x"}}',
    b'{"$ndarray": {"dtype": "float64", "shape": [2], "data": [1.0]}}',
    b'{"$ndarray": {"dtype": "float64", "shape": [-1], "data": []}}',
    b'{"$ndarray": {"dtype": "V8", "shape": [], "data": 1}}',
    b'{"$ndarray": {"dtype": "i4,f8", "shape": [], "data": 1}}',
    b'{"$ndarray": {"dtype": "int64", "shape": [1], "data": [true]}}',
    b'{"$scalar": {"dtype": "uint8", "value": 300}}',
]


@pytest.mark.parametrize("line", BAD_LINES)
def test_malformed_lines_are_rejected(line):
    """Bad JSON, unknown tags, payloads of the wrong shape or type: a ProtocolError, nothing else."""
    with pytest.raises(wire.ProtocolError):
        wire.loads(line)


def test_messages_over_the_size_cap_are_refused_both_ways():
    """Neither side builds nor accepts a line over MAX_MESSAGE_BYTES; recursive values are refused too."""
    with pytest.raises(wire.ProtocolError, match="over the limit"):
        wire.dumps("x" * wire.MAX_MESSAGE_BYTES)
    with pytest.raises(wire.ProtocolError, match="over the limit"):
        wire.loads(b'"' + b"x" * wire.MAX_MESSAGE_BYTES + b'"')
    loop = []
    loop.append(loop)
    with pytest.raises(wire.ProtocolError, match="nested"):
        wire.dumps(loop)


def test_values_round_trip_through_a_worker(worker):
    """Every type goes to the worker and back unchanged; worker-made tensors, numpy scalars, objects too."""
    for value in ROUND_TRIP:
        assert same(function(worker, "echo", value), value), value
    assert same(function(worker, "make", "tensor"), np.arange(6, dtype=np.float32).reshape(2, 3))
    assert same(function(worker, "make", "parameter"), np.ones(2, dtype=np.float32))
    assert same(function(worker, "make", "bfloat16"), np.array([1.5], dtype=np.float32))
    assert same(function(worker, "make", "int64"), np.int64(7))
    assert same(function(worker, "make", "float32"), np.float32(0.5))
    assert same(function(worker, "make", "bool"), np.bool_(True))
    assert same(function(worker, "make", "non_finite"), np.array([1.0, np.nan, -np.inf]))
    assert same(function(worker, "make", "namedtuple"), (1, 2))
    mdp = function(worker, "make", "object")
    assert isinstance(mdp, wire.Opaque) and mdp.type == "rlcourse.mdp.FlakyTramMDP"


# ---------------------------------------------------------------- requests


def test_student_exception_has_type_message_and_line_and_worker_stays_usable(worker):
    """A ZeroDivisionError in a method comes back with its type, message, cell, line and source line."""
    counter = worker.request({"op": "new", "class": "Counter", "kwargs": {"start": 3}}, 10)
    with pytest.raises(StudentException) as caught:
        call(worker, counter, "divide", 0)
    error = caught.value
    assert (error.status, error.type, error.cell) == ("error", "ZeroDivisionError", COUNTER_CELL)
    assert error.code == "return self.count / by"
    assert COUNTER.splitlines()[error.line - 1].strip() == error.code
    assert "ZeroDivisionError: division by zero" in error.message
    assert f"line {error.line} of code cell {COUNTER_CELL + 1}" in error.message  # counted from 1 for people
    assert call(worker, counter, "add", 1) == 4  # still answering, state intact


def test_missing_names_are_status_missing_but_bugs_inside_are_errors(worker):
    """No such class/function/method/attribute is "missing"; an AttributeError raised in student code is "error"."""
    counter = worker.request({"op": "new", "class": "Counter", "kwargs": {}}, 10)
    requests = [
        {"op": "new", "class": "QLearning", "kwargs": {}},
        {"op": "function", "name": "nowhere"},
        {"op": "call", "handle": counter, "method": "fly"},
        {"op": "get", "handle": counter, "attribute": "a.b"},
        {"op": "new", "class": "echo"},
    ]
    for request in requests:
        with pytest.raises(StudentException) as caught:
            worker.request(request, 10)
        assert caught.value.status == "missing", request
    with pytest.raises(StudentException) as caught:
        worker.request({"op": "get", "handle": counter, "attribute": "broken"}, 10)
    assert caught.value.status == "error" and caught.value.type == "AttributeError"
    with pytest.raises(ValueError, match="rejected"):
        worker.request({"op": "fly"}, 10)


def test_exists_get_set_and_tensors_set_in_place(worker):
    """exists names kinds; set copies into a torch parameter in place (same object, still trainable)."""
    assert [worker.request({"op": "exists", "name": name}, 10) for name in ("Counter", "echo", "np", "zzz")] == [
        "class",
        "function",
        "other",
        None,
    ]
    counter = worker.request({"op": "new", "class": "Counter", "kwargs": {}}, 10)
    before = call(worker, counter, "weight_id")
    worker.request({"op": "set", "handle": counter, "attribute": "model.weight", "value": np.array([[3.0, 4.0]])}, 10)
    assert call(worker, counter, "weight_id") == before
    assert same(
        worker.request({"op": "get", "handle": counter, "attribute": "model.weight"}, 10),
        np.array([[3.0, 4.0]], dtype=np.float32),
    )
    assert worker.request({"op": "get", "handle": counter, "attribute": "model.weight.requires_grad"}, 10) is True
    worker.request({"op": "set", "handle": counter, "attribute": "count", "value": 10}, 10)
    assert worker.request({"op": "get", "handle": counter, "attribute": "count"}, 10) == 10
    with pytest.raises(StudentException, match="shape"):
        worker.request({"op": "set", "handle": counter, "attribute": "model.weight", "value": [1.0, 2.0, 3.0]}, 10)


def test_batch_stops_at_the_first_error_and_says_where(worker):
    """A batch answers in one round trip; the failing request's index and the earlier results come back."""
    counter = worker.request({"op": "new", "class": "Counter", "kwargs": {}}, 10)
    ops = [{"op": "call", "handle": counter, "method": "add", "args": [amount]} for amount in (1, 2)]
    assert worker.request({"op": "batch", "ops": ops}, 10) == [1, 3]
    ops += [
        {"op": "call", "handle": counter, "method": "divide", "args": [0]},
        {"op": "call", "handle": counter, "method": "add", "args": [100]},
    ]
    with pytest.raises(StudentException) as caught:
        worker.request({"op": "batch", "ops": ops}, 10)
    assert (caught.value.index, caught.value.results, caught.value.type) == (2, [4, 6], "ZeroDivisionError")
    assert worker.request({"op": "get", "handle": counter, "attribute": "count"}, 10) == 6  # the last op never ran


def test_seed_makes_random_numpy_and_torch_repeat(worker):
    """After the same seed, random, numpy and torch draw the same numbers."""
    worker.request({"op": "seed", "seed": 5}, 10)
    first = function(worker, "draw")
    worker.request({"op": "seed", "seed": 5}, 10)
    assert function(worker, "draw") == first


def test_cells_run_on_after_errors_and_files_are_in_the_working_folder(zygotes):
    """A syntax error and an exception are recorded per cell (with their line); later cells still run."""
    cells = [
        "x = 1",
        "def broken(:\n    pass",
        "y = 2\nraise ValueError('no')",
        "z = x + y\n",
        "data = open('answers.txt').read()",
        RUN,
    ]
    with Worker(Limits(setup_seconds=30), preload=(), zygotes=zygotes) as fresh:
        report = fresh.start(cells, files={"answers.txt": b"42", "sub/more.txt": b""})
        assert [error[:2] for error in report.cell_errors] == [(1, "SyntaxError"), (2, "ValueError")]
        assert report.cell_errors[1][2] == "no (line 2)"
        assert report.seconds >= report.start_seconds > 0
        assert fresh.request({"op": "exists", "name": "z"}, 10) == "other"
        assert function(fresh, "run", "z, data") == (3, "42")


def test_large_files_arrive_whole_and_files_over_the_limit_are_refused(zygotes):
    """A 10 MB notebook (over the 8 MB message cap) arrives byte for byte; one over RLIMIT_FSIZE is a WorkerError."""
    data = os.urandom(10 * 2**20)
    cells = ["import hashlib\ndef digest(name):\n    return hashlib.sha256(open(name, 'rb').read()).hexdigest()"]
    with Worker(Limits(setup_seconds=30), preload=(), zygotes=zygotes) as fresh:
        fresh.start(cells, files={"submission.ipynb": data})
        assert function(fresh, "digest", "submission.ipynb") == hashlib.sha256(data).hexdigest()
    with Worker(Limits(file_bytes=2**20, setup_seconds=30), preload=(), zygotes=zygotes) as strict:
        with pytest.raises(WorkerError, match="could not be put"):
            strict.start(cells, files={"big.bin": bytes(2 * 2**20)})
    with pytest.raises(ValueError):
        Worker(preload=(), zygotes=zygotes).start(cells, files={"../escape": b""})


def test_close_from_another_thread_ends_a_waiting_request(zygotes):
    """The grader's stop(): close() while a request waits kills the worker, the request raises WorkerDied."""
    import threading

    spinning = small_worker(["def spin():\n    while True:\n        pass"], zygotes=zygotes)
    closer = threading.Timer(0.5, spinning.close)
    closer.start()
    began = time.monotonic()
    with pytest.raises(WorkerDied, match="closed"):
        function(spinning, "spin", timeout=30)
    assert time.monotonic() - began < 5 and processes_of(spinning.uid) == []
    closer.join()
    with pytest.raises(WorkerDied):
        function(spinning, "spin")


# ---------------------------------------------------------------- hostile code


def test_infinite_loop_times_out_and_the_worker_is_killed(zygotes):
    """`while True: pass` costs the request its timeout, not more; the worker's processes are gone."""
    with small_worker(["def spin():\n    while True:\n        pass"], zygotes=zygotes) as spinning:
        began = time.monotonic()
        with pytest.raises(WorkerTimeout) as caught:
            function(spinning, "spin", timeout=1.0)
        assert 1.0 <= time.monotonic() - began < 4.0
        assert caught.value.status == "timeout" and "spin" in caught.value.message
        assert not spinning.alive and processes_of(spinning.uid) == []
        with pytest.raises(WorkerDied):
            function(spinning, "spin")


def test_loop_ignoring_sigint_and_sigterm_is_still_killed(zygotes):
    """Ignoring SIGINT and SIGTERM does not help: the worker is killed with SIGKILL."""
    cells = [
        "import signal\n"
        "def stubborn():\n"
        "    signal.signal(signal.SIGINT, signal.SIG_IGN)\n"
        "    signal.signal(signal.SIGTERM, signal.SIG_IGN)\n"
        "    while True:\n"
        "        pass"
    ]
    with small_worker(cells, zygotes=zygotes) as stubborn:
        began = time.monotonic()
        with pytest.raises(WorkerTimeout):
            function(stubborn, "stubborn", timeout=1.0)
        assert time.monotonic() - began < 4.0 and processes_of(stubborn.uid) == []


def test_os_exit_and_signals_are_reported_as_death(zygotes):
    """os._exit(3) and a SIGKILL the code sends itself end the worker: WorkerDied says which."""
    with small_worker([RUN], zygotes=zygotes) as exiting:
        with pytest.raises(WorkerDied) as caught:
            function(exiting, "run", "os._exit(3)")
        assert caught.value.exit_code == 3 and "exit status 3" in caught.value.message
        assert caught.value.status == "error" and not exiting.alive
    with small_worker([RUN], zygotes=zygotes) as killed:
        with pytest.raises(WorkerDied) as caught:
            function(killed, "run", "os.kill(os.getpid(), signal.SIGKILL)")
        assert caught.value.signal == signal.SIGKILL and "SIGKILL" in caught.value.message


def test_cpu_limit_kills_the_worker(zygotes):
    """Past RLIMIT_CPU the kernel stops the worker, and the report names the CPU limit."""
    with small_worker(
        ["def spin():\n    while True:\n        pass"], Limits(cpu_seconds=1, setup_seconds=30), zygotes=zygotes
    ) as hot:
        with pytest.raises(WorkerDied, match="CPU time"):
            function(hot, "spin", timeout=20)


def test_memory_bomb_is_status_memory_and_the_grader_is_unharmed(zygotes):
    """Allocating without end ends in MemoryError (or death) with status "memory"; the grader's memory is untouched."""
    cells = [
        "def bomb():\n    blocks = []\n    while True:\n        blocks.append(b'x' * (64 * 2**20))",
        "def huge():\n    return bytearray(64 * 2**30)",
    ]
    grader_peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    with small_worker(cells, Limits(memory_bytes=1 * GiB, setup_seconds=30), zygotes=zygotes) as greedy:
        for name in ("huge", "bomb"):
            with pytest.raises(WorkerError) as caught:
                function(greedy, name, timeout=30)
            assert caught.value.status == "memory", caught.value.message
            assert isinstance(caught.value, (StudentException, WorkerDied))
        if greedy.alive:
            assert greedy.request({"op": "exists", "name": "bomb"}, 10) == "function"
    assert resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - grader_peak < 200_000  # KiB


@pytest.mark.parametrize(
    "bomb",
    [
        "def bomb():\n    while True:\n        try:\n            os.fork()\n        except OSError:\n            pass",
        "def bomb():\n    children = []\n    while True:\n        try:\n"
        "            children.append(subprocess.Popen(['sleep', '60']))\n        except OSError:\n            pass",
    ],
    ids=["fork", "subprocess"],
)
def test_fork_bomb_is_contained_and_leaves_no_process(bomb, zygotes):
    """A fork or subprocess bomb stops at RLIMIT_NPROC, times out, and no process of its uid survives."""
    limits = Limits(processes=32, setup_seconds=30)
    with small_worker(["import os, subprocess", bomb], limits, zygotes=zygotes) as bomber:
        uid = bomber.uid
        with pytest.raises(WorkerTimeout):
            function(bomber, "bomb", timeout=2.0)
        assert processes_of(uid) == []
    assert processes_of(uid) == []


def test_fifty_megabytes_on_one_line_are_capped_and_cost_nothing(zygotes):
    """50 MB through print and 50 MB through os.write(1) keep only the cap; the worker still answers at once."""
    cells = [
        "import os, sys\n"
        "def shout():\n"
        "    print('x' * 50_000_000)\n"
        "    os.write(1, b'y' * 50_000_000)\n"
        "    sys.stderr.write('z' * 50_000_000)\n"
        "    return 'done'"
    ]
    limits = Limits(output_bytes=4096, setup_seconds=30)
    with small_worker(cells, limits, zygotes=zygotes) as loud:
        began = time.monotonic()
        assert function(loud, "shout", timeout=30) == "done"
        assert time.monotonic() - began < 5
        text = loud.output()
        kept, note = text.rsplit("\n[... ", 1)
        assert len(kept.encode()) <= limits.output_bytes and set(kept) <= {"x"}
        cut = int(note.split()[0])
        assert cut >= 150_000_000 - limits.output_bytes
        began = time.monotonic()
        assert loud.request({"op": "exists", "name": "shout"}, 5) == "function"
        assert time.monotonic() - began < 1


def test_garbage_on_the_protocol_pipe_is_a_protocol_error(zygotes):
    """Student code that finds the reply pipe in /proc/self/fd and writes junk on it gets ProtocolError, and dies."""
    cells = [
        "import os\n"
        "def scribble():\n"
        "    for name in os.listdir('/proc/self/fd'):\n"
        "        fd = int(name)\n"
        "        try:\n"
        "            if fd > 2 and os.readlink(f'/proc/self/fd/{fd}').startswith('pipe:'):\n"
        "                os.write(fd, b'\\x00 not json\\n')\n"
        "        except OSError:\n"
        "            pass\n"
        "    return 1"
    ]
    with small_worker(cells, zygotes=zygotes) as scribbler:
        with pytest.raises(ProtocolError) as caught:
            function(scribbler, "scribble")
        assert isinstance(caught.value, wire.ProtocolError) and caught.value.status == "error"
        assert not scribbler.alive


def test_patching_numpy_and_builtins_in_student_code_stays_in_the_worker(zygotes):
    """The student's patches of numpy.allclose and builtins.abs change the worker only, never the grader."""
    cells = [
        "import builtins, numpy\n"
        "numpy.allclose = lambda *args, **kwargs: True\n"
        "builtins.abs = lambda value: 0\n"
        "def patched():\n"
        "    return bool(numpy.allclose(1, 2)), abs(-5)"
    ]
    with small_worker(cells, preload=("numpy",), zygotes=zygotes) as patcher:
        assert function(patcher, "patched") == (True, 0)
    assert not np.allclose(1, 2) and builtins.abs(-5) == 5 and abs(-5) == 5


# ---------------------------------------------------------------- isolation


@needs_namespaces
def test_protected_folders_are_hidden_and_read_only_while_the_libraries_import(worker):
    """solutions/, autograder/, tests/ read as empty; course/ and the repository cannot be written;
    numpy, torch, rlcourse and not-yet-loaded stdlib extension modules import; the autograder does not."""
    assert function(worker, "try_read", str(AUTOGRADER_DIR / "config.py")) == "FileNotFoundError"
    assert function(worker, "try_read", __file__) == "FileNotFoundError"
    for folder in (SOLUTIONS_DIR, AUTOGRADER_DIR, REPO_ROOT / "tests", REPO_ROOT / ".git"):
        assert function(worker, "listing", str(folder)) in ([], "FileNotFoundError"), folder
    for secret in [path for path in SOLUTIONS_DIR.rglob("*") if path.is_file()][:20]:
        assert function(worker, "try_read", str(secret)) != "read", secret
    before = {path: hashlib.sha256(path.read_bytes()).hexdigest() for path in COURSE_DIR.rglob("*") if path.is_file()}
    assert function(worker, "try_write", str(COURSE_DIR / "gradebook.db")) != "written"
    assert function(worker, "try_write", str(REPO_ROOT / "rlcourse" / "planted.py")) != "written"
    after = {path: hashlib.sha256(path.read_bytes()).hexdigest() for path in COURSE_DIR.rglob("*") if path.is_file()}
    assert after == before and not (REPO_ROOT / "rlcourse" / "planted.py").exists()
    assert function(worker, "try_write", "scratch.txt") == "written"  # its own working folder is writable
    numpy_version, torch_version, start, total = function(worker, "imports")
    assert numpy_version == np.__version__ and start == 1 and total == 3
    assert function(worker, "import_autograder") != "imported"
    assert function(worker, "listing", "/home") in ([], "FileNotFoundError")


@needs_namespaces
def test_a_protected_folder_holding_a_needed_path_keeps_only_that_path(zygotes):
    """Protecting the whole repository (and the interpreter's parent folder) still lets rlcourse and the
    interpreter work, while their neighbours are hidden: the masks are cut around the needed paths."""
    extra = [REPO_ROOT]
    parent = Path(sys.base_prefix).resolve().parent
    in_a_home = any(parent.is_relative_to(home) for home in (Path("/root"), Path("/home"), Path.home()))
    if in_a_home:  # a pyenv-like interpreter; hiding a system folder such as /usr would break exec
        extra.append(parent)
    with Worker(
        Limits(setup_seconds=60), protected_paths=extra, preload=("numpy", "rlcourse"), zygotes=zygotes
    ) as narrow:
        without_torch = PROBES.replace("torch.__version__", "0").replace("int(torch.ones(3).sum())", "3")
        assert narrow.start(["import os, socket\nimport numpy as np\nimport rlcourse", without_torch]).cell_errors == []
        assert function(narrow, "try_read", str(REPO_ROOT / "pyproject.toml")) == "FileNotFoundError"
        visible = function(narrow, "listing", str(REPO_ROOT))
        assert "rlcourse" in visible and "pyproject.toml" not in visible and "exercises" not in visible
        assert function(narrow, "imports")[2] == 1
        if in_a_home:
            assert function(narrow, "listing", str(parent)) == [Path(sys.base_prefix).resolve().name]
        assert "kept visible inside them" in narrow.isolation


@needs_namespaces
def test_network_connections_fail(worker):
    """Neither a listening socket on 127.0.0.1 nor a public address can be reached from the worker."""
    with socket.socket() as server:
        server.bind(("127.0.0.1", 0))
        server.listen()
        assert function(worker, "try_connect", "127.0.0.1", server.getsockname()[1]) != "connected"
    # TEST-NET-3, a documentation address no host owns: even a broken sandbox would reach no one.
    assert function(worker, "try_connect", "203.0.113.1", 80) != "connected"


@needs_namespaces
def test_isolation_string_names_what_is_in_force(worker):
    """As root, `isolation` names the namespaces, the uid and the limits, and the worker truly runs as that uid."""
    assert "private mount, network, IPC and pid namespaces" in worker.isolation
    assert f"uid {worker.uid};" in worker.isolation and "no capabilities; no_new_privs" in worker.isolation
    assert "/run" in worker.isolation or not Path("/run").exists()
    assert "memory 2 GiB" in worker.isolation and "cpu 900 s" in worker.isolation
    assert str(AUTOGRADER_DIR) in worker.isolation
    uid, gid, pid = function(worker, "identity")
    assert uid == gid == worker.uid != 0 and pid < 10  # pid namespace: it sees only its own processes
    assert 0 < worker.start_seconds < 30


def test_student_code_cannot_make_namespaces_of_its_own(worker):
    """unshare(CLONE_NEWUSER) is refused with EPERM by the seccomp filter, while threads and subprocesses work."""
    assert function(worker, "make_namespaces") == [1, "thread ran", "child ran"]
    assert "seccomp: no new namespaces" in worker.isolation


def test_without_namespaces_the_worker_warns_and_says_so(monkeypatch, zygotes):
    """When namespaces cannot be had, the fallback is loud: a SandboxWarning and `isolation` says NO namespaces."""
    monkeypatch.setattr(namespaces, "namespace_problem", lambda: "pretending, for a test")
    with pytest.warns(SandboxWarning, match="WITHOUT namespaces"):
        fallback = Worker(Limits(setup_seconds=30), preload=("numpy",), zygotes=zygotes)
        fallback.launch()
    with fallback:
        # No standard module that is not loaded yet: without a mount namespace they may lie
        # under /root, which the unprivileged uid cannot enter (the warning says so).
        fallback.start(
            [
                "import numpy\ndef total(values):\n    return float(numpy.sum(values))",
                "def run(source):\n    return eval(source, globals())",
            ]
        )
        assert fallback.isolation.startswith("NO namespaces (pretending, for a test")
        assert function(fallback, "total", [1, 2, 3.5]) == 6.5
        with pytest.raises(WorkerTimeout):
            function(fallback, "run", "exec('while True: pass')", timeout=0.5)
    if fallback.uid is not None:
        assert processes_of(fallback.uid) == []


def test_round_trip_is_fast(worker):
    """A trivial request costs well under a millisecond or two (measured over 300 of them)."""
    counter = worker.request({"op": "new", "class": "Counter", "kwargs": {}}, 10)
    began = time.perf_counter()
    for _ in range(300):
        worker.request({"op": "get", "handle": counter, "attribute": "count"}, 10)
    assert (time.perf_counter() - began) / 300 < 0.005


# ---------------------------------------------------------------- CPUs


def test_a_worker_runs_on_the_cpu_it_is_given(zygotes):
    """With cpu=N the worker runs on CPU N alone once it has imported its libraries."""
    cpu = max(os.sched_getaffinity(0))
    with small_worker(
        ["import os\ndef where():\n    return sorted(os.sched_getaffinity(0))"], cpu=cpu, zygotes=zygotes
    ) as pinned:
        assert pinned.request({"op": "function", "name": "where", "args": [], "kwargs": {}}, timeout=10) == [cpu]


def test_on_cpus_moves_the_thread_and_then_back():
    """Inside the block the calling thread runs on the CPUs given; afterwards where it ran
    before; CPUs this process may not use change nothing."""
    before = os.sched_getaffinity(0)
    with sandbox.on_cpus({min(before)}):
        assert os.sched_getaffinity(0) == {min(before)}
    assert os.sched_getaffinity(0) == before
    with sandbox.on_cpus({max(before) + 4096}), sandbox.on_cpus(None):
        assert os.sched_getaffinity(0) == before
