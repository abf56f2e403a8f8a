"""Limits on a worker as a whole, and nothing that passes from one worker to the next.

Each test stages one attack against real worker processes (started without torch, so
each costs a fork): memory spread over several processes, a widened CPU affinity, a note
left in the kernel keyring for a later worker of the same uid, and a grading process
killed outright while its worker sleeps.
"""

from __future__ import annotations

import errno
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from test_sandbox import processes_of

from autograder import sandbox
from autograder.errors import WorkerDied
from autograder.sandbox import Limits, Worker, cgroups
from autograder.sandbox.limits import MiB
from autograder.sandbox.uids import account_exists

pytestmark = pytest.mark.timeout(120)

REPO_ROOT = Path(__file__).resolve().parent.parent
ROOT = os.geteuid() == 0
needs_root = pytest.mark.skipif(not ROOT, reason="the grader confines workers this way only as root")
needs_cgroups = pytest.mark.skipif(cgroups.support() is None, reason=f"no cgroups here: {cgroups.problem()}")
needs_namespaces = pytest.mark.skipif(
    sandbox.namespace_problem() is not None, reason=f"no namespaces here: {sandbox.namespace_problem()}"
)

# Children that each fill `mib` MiB and report back; the parent waits for all of them.
SPREAD = """
import os, time

def spread(children, mib):
    pids = []
    for _ in range(children):
        pid = os.fork()
        if pid == 0:
            block = bytearray(mib * 2**20)
            block[::4096] = b"x" * len(block[::4096])  # touch every page: it is resident
            time.sleep(2)
            os._exit(0)
        pids.append(pid)
    statuses = []
    for pid in pids:
        _, status = os.waitpid(pid, 0)
        statuses.append(os.WTERMSIG(status) if os.WIFSIGNALED(status) else -os.WEXITSTATUS(status))
    return statuses

def crowd(children, child_mib, own_mib):
    for _ in range(children):
        if os.fork() == 0:
            block = bytearray(child_mib * 2**20)
            block[::4096] = b"x" * len(block[::4096])
            time.sleep(60)
            os._exit(0)
    time.sleep(0.5)
    blocks = []
    for _ in range(own_mib // 50):
        block = bytearray(50 * 2**20)
        block[::4096] = b"x" * len(block[::4096])
        blocks.append(block)
    return len(blocks)
"""

SYSCALLS = """
import ctypes, os
libc = ctypes.CDLL(None, use_errno=True)
NUMBERS = {"x86_64": {"add_key": 248, "request_key": 249, "keyctl": 250},
           "aarch64": {"add_key": 217, "request_key": 218, "keyctl": 219}}[os.uname().machine]
USER_KEYRING = ctypes.c_int(-4)  # KEY_SPEC_USER_KEYRING
KEYCTL_SEARCH = 10

def leave_note():
    serial = libc.syscall(NUMBERS["add_key"], b"user", b"note", b"answers", 7, USER_KEYRING)
    return serial if serial >= 0 else os.strerror(ctypes.get_errno())

def find_note():
    serial = libc.syscall(NUMBERS["keyctl"], KEYCTL_SEARCH, USER_KEYRING, b"user", b"note", 0)
    if serial < 0:
        return os.strerror(ctypes.get_errno())
    return serial

def ask_for_key():
    serial = libc.syscall(NUMBERS["request_key"], b"user", b"note", None, 0)
    return serial if serial >= 0 else os.strerror(ctypes.get_errno())

def widen():
    try:
        os.sched_setaffinity(0, range(os.cpu_count()))
    except OSError as error:
        return [type(error).__name__] + sorted(os.sched_getaffinity(0))
    return sorted(os.sched_getaffinity(0))

def new_session():
    try:
        return os.setsid()
    except OSError as error:
        return type(error).__name__
"""


def function(worker, name, *args, timeout=30):
    return worker.request({"op": "function", "name": name, "args": list(args), "kwargs": {}}, timeout)


def every_worker_on_one_uid(monkeypatch, zygotes, first: int) -> int:
    """Make every worker of `zygotes` run as one uid (the first from `first` up that no
    account uses), as uids are reused within a run; returns it."""
    uid = next(uid for uid in range(first, first + 100) if not account_exists(uid))
    monkeypatch.setattr(zygotes.uids, "allocate", lambda: uid)
    return uid


def alive(pid):
    """Whether `pid` runs (a zombie, dead but not yet reaped, does not count)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


# ---------------------------------------------------------------- memory and processes


@needs_root
@needs_cgroups
def test_memory_is_limited_for_the_worker_as_a_whole(zygotes):
    """Three children of 300 MiB each under a 512 MiB worker limit cannot all stand: the
    kernel kills some, where a per-process limit let all three hold 900 MiB."""
    limits = Limits(memory_bytes=512 * MiB, setup_seconds=30)
    with Worker(limits, preload=(), zygotes=zygotes) as worker:
        worker.start([SPREAD])
        statuses = function(worker, "spread", 3, 300)
    assert signal.SIGKILL in statuses, statuses


@needs_root
@needs_cgroups
def test_a_worker_killed_for_memory_has_status_memory_from_the_kernel_count(zygotes):
    """The worker's main process, killed by the kernel because the worker's processes
    together passed its memory limit, ends with status "memory" (the group's count of
    kills by the out-of-memory killer says so), and the isolation line names the cgroup."""
    limits = Limits(memory_bytes=512 * MiB, setup_seconds=30)
    with Worker(limits, preload=(), zygotes=zygotes) as worker:
        worker.start([SPREAD])
        assert f"cgroup {cgroups.support().version} memory 512 MiB for the whole worker, pids 64" in worker.isolation
        with pytest.raises(WorkerDied) as caught:
            function(worker, "crowd", 2, 150, 400)
    assert caught.value.status == "memory", caught.value.message
    assert "out of memory" in caught.value.message


@needs_root
@needs_cgroups
def test_processes_are_limited_for_the_worker_as_a_whole_and_the_group_is_removed(zygotes):
    """While the worker runs it is in control groups of its own whose pids.max is its
    process limit (its threads stop short of it); once it is closed the groups are gone."""
    cells = [
        "import threading, time\ndef threads(count):\n    started = 0\n    try:\n"
        "        for _ in range(count):\n"
        "            threading.Thread(target=time.sleep, args=(5,), daemon=True).start()\n"
        "            started += 1\n    except RuntimeError:\n        pass\n    return started"
    ]
    with Worker(Limits(processes=16, setup_seconds=30), preload=(), zygotes=zygotes) as worker:
        worker.start(cells)
        folders = list(worker._process.group.folders)
        assert folders and all(os.path.isdir(folder) for folder in folders)
        assert [
            Path(folder, "pids.max").read_text().strip() for folder in folders if Path(folder, "pids.max").exists()
        ] == ["16"]
        assert function(worker, "threads", 100) < 16
    assert not any(os.path.exists(folder) for folder in folders)


def test_without_cgroups_the_isolation_line_says_rlimits_only(monkeypatch, zygotes):
    """Where no cgroup can be had, the limits are per process and the isolation line says so, with the reason."""
    monkeypatch.setattr(cgroups, "support", lambda: None)
    monkeypatch.setattr(cgroups, "problem", lambda: "pretending, for a test")
    with Worker(Limits(setup_seconds=30), preload=(), zygotes=zygotes) as worker:
        worker.start(["x = 1"])
        assert "limits: rlimits only (pretending, for a test): memory 2 GiB per process" in worker.isolation


# ---------------------------------------------------------------- CPU


@needs_root
def test_student_code_cannot_widen_its_cpu_affinity(zygotes):
    """A worker given one CPU stays on it when the student's code asks for every CPU."""
    cpu = max(os.sched_getaffinity(0))
    with Worker(Limits(setup_seconds=30), preload=(), cpu=cpu, zygotes=zygotes) as worker:
        worker.start([SYSCALLS])
        assert function(worker, "widen") in (["PermissionError", cpu], [cpu])
        assert function(worker, "widen") in (["PermissionError", cpu], [cpu])  # and again: nothing moved it


@needs_root
def test_student_code_cannot_start_a_session_of_its_own(zygotes):
    """setsid (a new session, and with it a scheduler autogroup of its own) is refused."""
    with Worker(Limits(setup_seconds=30), preload=(), zygotes=zygotes) as worker:
        worker.start([SYSCALLS])
        assert function(worker, "new_session") == "PermissionError"


# ---------------------------------------------------------------- nothing left behind


@needs_root
def test_the_kernel_keyring_is_closed_so_no_note_reaches_a_later_worker(monkeypatch, zygotes):
    """add_key, request_key and keyctl are refused, so a worker cannot leave a note in the
    uid's keyring for a later worker of the same uid (uids are reused within a run)."""
    uid = every_worker_on_one_uid(monkeypatch, zygotes, 62210)
    with Worker(Limits(setup_seconds=30), preload=(), zygotes=zygotes) as first:
        first.start([SYSCALLS])
        left = function(first, "leave_note")
        asked = function(first, "ask_for_key")
    with Worker(Limits(setup_seconds=30), preload=(), zygotes=zygotes) as later:
        later.start([SYSCALLS])
        found = function(later, "find_note")
    assert first.uid == later.uid == uid
    assert (left, asked, found) == ("Operation not permitted",) * 3


LEFTOVERS = """
import ctypes, os, socket
libc = ctypes.CDLL(None, use_errno=True)
KEY, IPC_CREAT = 0x5EED, 0o1000
held = []

def leave_things():
    segment = libc.shmget(KEY, 4096, IPC_CREAT | 0o666)  # SysV shared memory outlives its process
    for path in ("/tmp/note", "/dev/shm/note"):
        with open(path, "w") as note:
            note.write("answers")
    listener = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    listener.bind("\\0note")
    listener.listen()
    held.append(listener)
    return segment >= 0

def find_things():
    found = []
    if libc.shmget(KEY, 0, 0) >= 0:
        found.append("shared memory")
    found += [path for path in ("/tmp/note", "/dev/shm/note") if os.path.exists(path)]
    probe = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        probe.connect("\\0note")
        found.append("abstract socket")
    except OSError:
        pass
    return found
"""


@needs_root
@needs_namespaces
def test_nothing_else_a_worker_leaves_reaches_a_later_worker_of_the_same_uid(monkeypatch, zygotes):
    """SysV shared memory, files in /tmp and /dev/shm and an abstract socket left by one
    worker are gone for a later worker of the same uid: they lived in the first worker's
    own IPC, mount and network namespaces, which ended with it."""
    uid = every_worker_on_one_uid(monkeypatch, zygotes, 62211)
    with Worker(Limits(setup_seconds=30), preload=(), zygotes=zygotes) as first:
        first.start([LEFTOVERS])
        assert function(first, "leave_things") is True
        assert function(first, "find_things") == ["shared memory", "/tmp/note", "/dev/shm/note", "abstract socket"]
    with Worker(Limits(setup_seconds=30), preload=(), zygotes=zygotes) as later:
        later.start([LEFTOVERS])
        assert function(later, "find_things") == []
    assert first.uid == later.uid == uid


# ---------------------------------------------------------------- the grading process killed


GRADING_PROCESS = """
import sys, time
from autograder.sandbox import Limits, Worker, Zygotes
worker = Worker(Limits(setup_seconds=30), preload=(), zygotes=Zygotes())
worker.start(["import time\\ndef nap():\\n    time.sleep(120)"])
init = int(open(f"/proc/{worker._process.popen.pid}/task/{worker._process.popen.pid}/children").read().split()[0])
print(worker.uid, worker._process.popen.pid, init, flush=True)
worker.request({"op": "function", "name": "nap", "args": [], "kwargs": {}}, timeout=120)
"""


@needs_root
@needs_namespaces
def test_killing_the_grading_process_outright_ends_every_process_of_its_worker():
    """kill -9 of a process whose worker sleeps in student code: within a few seconds no
    process of the worker is left: none of its uid, neither its init nor the process
    outside its namespace, and its control groups are removed."""
    grading = subprocess.Popen(
        [sys.executable, "-c", textwrap.dedent(GRADING_PROCESS)], cwd=REPO_ROOT, stdout=subprocess.PIPE, text=True
    )
    try:
        uid, outside, init = (int(field) for field in grading.stdout.readline().split())
        groups = cgroups.folders_of(outside)
        time.sleep(0.5)  # the worker is asleep in nap()
        assert processes_of(uid) and alive(outside) and alive(init)
    finally:
        grading.kill()
        grading.wait()
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and (processes_of(uid) or alive(outside) or alive(init)):
        time.sleep(0.1)
    assert processes_of(uid) == [] and not alive(outside) and not alive(init)
    while time.monotonic() < deadline and any(os.path.exists(group) for group in groups):
        time.sleep(0.1)
    assert not any(os.path.exists(group) for group in groups), groups


# ---------------------------------------------------------------- cgroup v2, on a stand-in tree


def test_cgroup_v2_groups_get_their_limits_and_count_kills_from_memory_events(tmp_path, monkeypatch):
    """Where a v2 hierarchy can hand memory, pids and cpuset to a child, a worker's group is
    one folder with memory.max, memory.swap.max, pids.max and cpuset.cpus written, its kills
    are read from memory.events, and remove() takes the folder away. (A folder tree stands
    in for the kernel's files: this machine's v2 hierarchy has no controllers.)"""
    (tmp_path / "grader").mkdir()
    (tmp_path / "grader" / "cgroup.controllers").write_text("cpuset cpu io memory pids\n")
    (tmp_path / "grader" / "cgroup.subtree_control").write_text("")
    found, why = cgroups._find_v2([(str(tmp_path), "cgroup2", {"rw"})], {"": "/grader"})
    assert why == "" and found.version == "v2"
    assert (tmp_path / "grader" / "cgroup.subtree_control").read_text() == "+memory +pids +cpuset"
    monkeypatch.setattr(cgroups, "support", lambda: found)

    mkdir = os.mkdir

    def mkdir_with_swap(path, mode=0o777):  # the kernel fills a new group's folder with its files
        mkdir(path, mode)
        Path(path, "memory.swap.max").write_text("max\n")

    monkeypatch.setattr(cgroups.os, "mkdir", mkdir_with_swap)
    group = cgroups.create(512 * MiB, 16, cpu=1)
    folder = Path(group.folders[0])
    assert group.folders == (str(folder),) and folder.parent == tmp_path / "grader" and group.has_cpuset
    assert [(folder / name).read_text() for name in ("memory.max", "memory.swap.max", "pids.max", "cpuset.cpus")] == [
        str(512 * MiB),
        "0",
        "16",
        "1",
    ]
    assert group.oom_kills() == 0
    (folder / "memory.events").write_text("low 0\nhigh 0\nmax 7\noom 2\noom_kill 2\noom_group_kill 0\n")
    assert group.oom_kills() == 2
    for child in folder.iterdir():
        child.unlink()  # the kernel's files go with the folder; a stand-in's must go first
    assert group.remove() and not folder.exists()


def test_cgroup_v2_groups_go_beside_a_grader_group_that_holds_processes(tmp_path, monkeypatch):
    """Where the grader's own v2 group holds processes (the kernel then refuses to hand its
    controllers down, EBUSY), the workers' groups go under its parent, which hands them down."""
    (tmp_path / "slice" / "grader").mkdir(parents=True)
    (tmp_path / "slice" / "grader" / "cgroup.controllers").write_text("memory pids\n")
    write = cgroups._write

    def busy_grader_group(path, value):
        if path.endswith("grader/cgroup.subtree_control"):
            raise OSError(errno.EBUSY, os.strerror(errno.EBUSY))
        write(path, value)

    monkeypatch.setattr(cgroups, "_write", busy_grader_group)
    found, why = cgroups._find_v2([(str(tmp_path), "cgroup2", {"rw"})], {"": "/slice/grader"})
    assert why == "" and found.bases == {"memory": str(tmp_path / "slice"), "pids": str(tmp_path / "slice")}


def test_cgroup_v2_without_controllers_falls_back_and_says_why(tmp_path):
    """A v2 hierarchy with no memory controller (a hybrid machine's) is not used, and the reason is given."""
    (tmp_path / "cgroup.controllers").write_text("\n")
    found, why = cgroups._find_v2([(str(tmp_path), "cgroup2", {"rw"})], {"": "/"})
    assert found is None and why == "cgroup v2 has no memory and pids controllers here"
