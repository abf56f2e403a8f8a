"""Start and talk to a student worker: isolation, limits, time-outs, capped output.

A `Worker` is a fresh process that runs a submission's code cells and then answers the
grader's requests ("build class X", "call method m", ...) with plain data (sandbox_worker.wire).
Its own code is the sandbox_worker package, which the worker's root holds read-only
while the autograder folder is hidden from the student. Workers are forked by a *zygote*,
a process that has imported numpy, matplotlib and torch (or what the assignment needs)
once, serving every grading process of the command on a socket of its own (see
sandbox_worker/zygote.py), so a new worker costs milliseconds rather than seconds of imports.

As root, the worker gets new mount, network, IPC and pid namespaces (as `unshare --mount
--net --pid --ipc --fork --kill-child --mount-proc` would give): a root file system built
from nothing, holding only an allowlist bound in read-only (allowlist.py: the interpreter,
its libraries, rlcourse) and a fresh /tmp; no network; and a pid namespace, so killing
its first process kills every
process the student started. It then drops to an unprivileged uid of its own (so
RLIMIT_NPROC counts only its processes) with resource limits on memory, CPU time, file
size, processes and open files. Without root, or where namespaces fail, it falls back to
a plain process with the limits only, and says so.

    with Worker() as worker:
        report = worker.start(cells)               # runs the cells; lists their errors
        agent = worker.request({"op": "new", "class": "QLearning", "kwargs": {}}, timeout=5)
        action = worker.request({"op": "call", "handle": agent, "method": "get_action",
                                 "args": [1], "kwargs": {}}, timeout=5)

A Worker is used from one thread at a time; only close() may come from another one.
"""

from __future__ import annotations

import atexit
import contextlib
import dataclasses
import functools
import json
import os
import pwd
import re
import select
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
import warnings
import weakref
from pathlib import Path
from typing import Any

from sandbox_worker import wire

from . import allowlist, cgroups, error_reports
from .config import AUTOGRADER_DIR, COURSE_DIR, REPO_ROOT, SOLUTIONS_DIR, TORCH_PRELOAD

KiB, MiB, GiB = 1024, 1024**2, 1024**3

PRELOAD = TORCH_PRELOAD  # unless told otherwise (see config.WORKER_PRELOAD)
UID_RANGE = range(61000, 62000)
SAFE_PATH = "/usr/local/bin:/usr/bin:/bin"
FILE_CHUNK_BYTES = 2 * MiB  # base64 makes it 2.7 MB: well under wire.MAX_MESSAGE_BYTES
WORKER_CRASHED = wire.WORKER_CRASHED  # the worker's exit status when its own code fails
# Nothing of the grader's environment reaches a worker; the numeric libraries get one thread.
CLEAN_ENVIRONMENT = {"PATH": SAFE_PATH, "LANG": "C.UTF-8", "LC_ALL": "C.UTF-8", "OMP_NUM_THREADS": "1",
                     "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MPLBACKEND": "Agg"}


@dataclasses.dataclass(frozen=True)
class Limits:
    """What one worker may use.

    Memory and processes are limited for the worker as a whole where the machine has
    cgroups (see cgroups.py); everywhere they are also resource limits of each process.
    """

    memory_bytes: int = 2 * GiB
    """Resident memory of all the worker's processes together (the cgroup's limit: past it
    the kernel kills one of them), and the address space of each (RLIMIT_AS: past it an
    allocation fails with a MemoryError the student can read)."""
    cpu_seconds: int = 900
    """CPU time of the whole worker life (RLIMIT_CPU); past it the kernel kills the worker."""
    file_bytes: int = 16 * MiB
    """Largest file the worker may write (RLIMIT_FSIZE); larger writes fail."""
    processes: int = 64
    """Processes and threads of the worker (the cgroup's pids.max, the sandbox's own two
    processes included) and of its uid (RLIMIT_NPROC): contains fork bombs."""
    open_files: int = 256
    """Open file descriptors per process (RLIMIT_NOFILE)."""
    output_bytes: int = 64 * KiB
    """How much of what the student's code prints is kept; the rest is counted and dropped."""
    setup_seconds: float = 120.0
    """Wall-clock time for starting the worker and running the program's cells."""
    folder_bytes: int = 64 * MiB
    """Size of the worker's private /tmp (its working folder lives there)."""


@dataclasses.dataclass(frozen=True)
class SetupReport:
    """What running the program's cells gave.

    cell_errors: (cell index, exception type, message with the line) for each cell that raised.
    output: what the cells printed (capped).
    seconds: wall-clock time of `start`, launching the process included.
    start_seconds: the part of it spent starting the process and importing the libraries.
    """

    cell_errors: list[tuple[int, str, str]]
    output: str
    seconds: float
    start_seconds: float = 0.0


# ---------------------------------------------------------------- errors


class WorkerError(Exception):
    """Something went wrong in the worker.

    status: "error", "timeout", "memory" or "missing" (results.STATUSES without passed/failed).
    message: what the student may read.
    """

    def __init__(self, message: str, status: str = "error"):
        super().__init__(message)
        self.message = message
        self.status = status


class StudentException(WorkerError):
    """The student's code raised, or lacks what the grader asked for. The worker is still usable.

    type, detail: the exception's type name and (truncated) message.
    cell, line, code: where in the program it happened (0-based code cell index, line, source line), if known.
    index, results: for a batch, which request failed and the results of those before it.
    Each was checked where the reply came in (error_reports): a str cut to its cap and safe
    to write anywhere, a cell index of the program, a line from 1, an index of the batch; or None.
    """

    def __init__(self, message, status="error", *, type=None, detail=None, cell=None, line=None, code=None,
                 index=None, results=None):
        super().__init__(message, status)
        self.type, self.detail, self.cell, self.line, self.code = type, detail, cell, line, code
        self.index, self.results = index, results


class WorkerTimeout(WorkerError):
    """A request ran past its time limit; the worker was killed."""

    def __init__(self, message):
        super().__init__(message, "timeout")


class WorkerDied(WorkerError):
    """The worker process ended by itself: os._exit, a signal, the CPU limit, memory."""

    def __init__(self, message, status="error", *, exit_code=None, signal=None):
        super().__init__(message, status)
        self.exit_code, self.signal = exit_code, signal


class ProtocolError(WorkerError, wire.ProtocolError):
    """The worker's reply was malformed (student code may write on the pipe); the worker was killed."""


class SandboxError(RuntimeError):
    """The sandbox itself could not be set up: the grader's or the machine's problem, not the student's."""


class SandboxWarning(UserWarning):
    """The worker runs with weaker isolation than intended."""


# ---------------------------------------------------------------- paths


def default_protected_paths() -> list[Path]:
    """What a student's code must never see: the instructor's folders, people's homes (the grader's
    own, /root, included) and /run, where local services keep their sockets.

    The worker's root holds only the allowlist, so these do not exist inside anyway; they are
    an extra check: one that lies inside a bound folder is covered there, and the worker
    reports each of them as hidden only after it has looked (see describe_isolation)."""
    return [SOLUTIONS_DIR, AUTOGRADER_DIR, REPO_ROOT / "tests", REPO_ROOT / "benchmarks", REPO_ROOT / ".git",
            COURSE_DIR, Path("/home"), Path("/root"), Path.home(), Path("/run")]


@functools.cache
def needed_paths(preload=PRELOAD) -> tuple[str, ...]:
    """The real paths the worker's Python needs: interpreter, libpython, standard library,
    virtualenv, site-packages, the preloaded packages and rlcourse (allowlist.python_paths).
    (Found once per set of libraries: every worker of a run asks for the same.)"""
    return tuple(sorted({os.path.realpath(path) for path in allowlist.python_paths(preload)
                         if os.path.exists(path)}))


def _closed_to_others(paths) -> list[str]:
    """The folders on the way to `paths` that other users cannot enter (such as /root, mode 700)."""
    closed = []
    for path in paths:
        for folder in [*reversed(Path(path).parents), Path(path)]:
            try:
                if not folder.stat().st_mode & 0o001 and str(folder) not in closed:
                    closed.append(str(folder))
            except OSError:
                pass
    return closed


def _resolve(paths) -> list[str]:
    resolved = []
    for path in paths:
        real = os.path.realpath(os.fspath(path))
        if real == "/":
            raise ValueError("the root folder cannot be a protected path")
        if real not in resolved:
            resolved.append(real)
    return resolved


# What the zygote's fork does (sandbox_worker.namespaces), tried once in a throwaway process.
NAMESPACE_PROBE = [sys.executable, "-I", "-B", "-m", "sandbox_worker", "--probe"]


@functools.cache
def namespace_problem() -> str | None:
    """Why the worker cannot have namespaces here, or None when it can (checked once per process)."""
    if os.geteuid() != 0:
        return "the grader is not running as root"
    probe = subprocess.run(NAMESPACE_PROBE, capture_output=True, text=True, timeout=30)
    if probe.returncode != 0:
        return f"new namespaces are refused here ({probe.stderr.strip()[-200:]})"
    return None


# ---------------------------------------------------------------- uids

_uid_lock = threading.Lock()
# Each uid handed out is claimed by a Unix socket bound to an abstract name of its own
# (UID_CLAIM): no other process, another grading process or another grader, can bind
# that name while the socket is open, and the kernel frees it when this process ends.
# A uid is claimed before any process runs as it, so a search of the running processes
# alone would miss it.
UID_CLAIM = "\0autograder-worker-uid-{uid}"
_uid_claims: dict[int, socket.socket] = {}


def _allocate_uid() -> int:
    """An unprivileged uid that no live worker (of any grader process) and no account uses."""
    with _uid_lock:
        busy = _running_uids() | set(_uid_claims)
        start = os.getpid() * 7 % len(UID_RANGE)  # different grader processes start apart
        for offset in range(len(UID_RANGE)):
            uid = UID_RANGE[(start + offset) % len(UID_RANGE)]
            if uid not in busy and not _account_exists(uid):
                claim = _claim(uid)
                if claim is not None:
                    _uid_claims[uid] = claim
                    return uid
    raise SandboxError(f"every uid in {UID_RANGE.start}-{UID_RANGE.stop - 1} is in use")


def _claim(uid: int) -> socket.socket | None:
    """The socket that claims `uid` for this process, or None if another process holds it."""
    claim = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    try:
        claim.bind(UID_CLAIM.format(uid=uid))
    except OSError:
        claim.close()
        return None
    return claim


def _release_uid(uid) -> None:
    with _uid_lock:
        claim = _uid_claims.pop(uid, None)
    if claim is not None:
        claim.close()


def _account_exists(uid) -> bool:
    try:
        pwd.getpwuid(uid)
        return True
    except KeyError:
        return False


def _running_uids() -> set[int]:
    """The real uids of every process on the machine."""
    uids = set()
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/status") as status:
                    uids.update(int(line.split()[1]) for line in status if line.startswith("Uid:"))
            except (OSError, IndexError, ValueError):
                pass  # the process ended meanwhile
    return uids


# ---------------------------------------------------------------- the process


class _Process:
    """One launched worker process tree and how to end all of it.

    Kept apart from Worker so a finalizer can kill it without keeping the Worker alive.
    """

    def __init__(self, popen: subprocess.Popen, namespaces: bool, group: cgroups.Group | None = None):
        self.popen = popen
        self.namespaces = namespaces
        self.group = group  # removed once every process of the worker is gone
        self.init_pidfd = None  # the worker's pid-1 process, seen from outside its namespace
        self.lock = threading.Lock()  # close() may kill from another thread

    def find_init(self) -> None:
        """Open a pidfd on the init of the worker's pid namespace (the only child of the
        process the zygote forked, which waits outside the namespace)."""
        pid = self.popen.pid
        try:
            with open(f"/proc/{pid}/task/{pid}/children") as children:
                child = int(children.read().split()[0])
            self.init_pidfd = os.pidfd_open(child)
        except (OSError, IndexError, ValueError):
            self.init_pidfd = None  # kill() then signals the outside process; its death kills init

    def kill(self) -> None:
        """SIGKILL everything, wait until it is gone, then remove the worker's control groups.

        With namespaces the init is killed first: the kernel then kills every process in
        its pid namespace, and the outside process exits only once init is reaped, so when `wait`
        returns no process of the worker is left.
        """
        with self.lock:
            self._kill()
            if self.group is not None:
                self.group.remove()
                self.group = None

    def oom_kills(self) -> int | None:
        """How many of the worker's processes the kernel killed for memory; None without a cgroup."""
        return None if self.group is None else self.group.oom_kills()

    def _kill(self) -> None:
        if self.popen.returncode is None:
            try:
                if self.init_pidfd is not None:
                    signal.pidfd_send_signal(self.init_pidfd, signal.SIGKILL)
                elif self.namespaces:
                    self.popen.kill()
                else:
                    os.killpg(self.popen.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
            try:
                self.popen.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.popen.kill()
                self.popen.wait()
        if not self.namespaces:
            self._empty_process_group()
        if self.init_pidfd is not None:
            os.close(self.init_pidfd)
            self.init_pidfd = None

    def _empty_process_group(self) -> None:
        """Without a pid namespace: kill what the student left in the process group, and wait
        (up to 5 s) until it is gone. A process that left the group with setsid escapes this."""
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline:
            try:
                os.killpg(self.popen.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                return
            time.sleep(0.01)


class _Spawned:
    """A process the zygote forked, watched and killed through a pidfd: the part of
    subprocess.Popen that `_Process` and `Worker` use. It is the zygote's child, not the
    grader's, so its exit status is not known here (its init reports on the status pipe)."""

    def __init__(self, pid: int, pidfd: int):
        self.pid = pid
        self.returncode: int | None = None
        self._pidfd = pidfd
        self._finalizer = weakref.finalize(self, os.close, pidfd)

    def poll(self) -> int | None:
        if self.returncode is None and select.select([self._pidfd], [], [], 0)[0]:
            self.returncode = 0
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        if self.returncode is None:
            if not select.select([self._pidfd], [], [], timeout)[0]:
                raise subprocess.TimeoutExpired(f"worker {self.pid}", timeout)
            self.returncode = 0
        return self.returncode

    def kill(self) -> None:
        if self.poll() is None:
            try:
                signal.pidfd_send_signal(self._pidfd, signal.SIGKILL)
            except ProcessLookupError:
                pass


class _Zygote:
    """The process that forks every worker (sandbox_worker.zygote's `serve_zygote`): it has
    imported the libraries in `preload` once, so a new worker costs a fork instead of
    seconds of imports. It runs only the worker package's own code, never a student's.

    It serves `connections` processes, each on a socket of its own: the process that
    starts it, or the grading processes about to be forked from it (each keeps its own
    socket with `keep_only`). It ends when every copy of every socket is closed (when the
    processes that use it close them, or exit)."""

    def __init__(self, preload: tuple[str, ...], connections: int = 1):
        pairs = [socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET) for _ in range(connections)]
        theirs = [far.fileno() for _, far in pairs]
        self.preload = preload
        self.home = tempfile.mkdtemp(prefix="sandbox-zygote-")  # matplotlib's settings and font cache
        settings = {"fds": theirs, "preload": list(preload)}
        try:
            self.popen = subprocess.Popen(
                [sys.executable, "-I", "-B", "-m", "sandbox_worker", "--zygote", json.dumps(settings)],
                stdin=subprocess.DEVNULL, pass_fds=theirs, cwd="/", start_new_session=True,
                env={**CLEAN_ENVIRONMENT, "HOME": self.home, "TMPDIR": self.home})
        finally:
            for _, far in pairs:
                far.close()
        self.sockets = [ours for ours, _ in pairs]
        self.socket = self.sockets[0]  # the one this process asks on
        self.pidfd = os.pidfd_open(self.popen.pid)  # tells its end in any process, not only its parent's
        self.starter = self.owner = os.getpid()  # a forked grading process uses its own (see keep_only)
        self.lock = threading.Lock()

    @property
    def usable(self) -> bool:
        return self.owner == os.getpid() and not select.select([self.pidfd], [], [], 0)[0]

    def spawn(self, config: dict, environment: dict, fds: dict[str, int]) -> _Spawned:
        """Fork a worker that runs sandbox_worker.worker.run(config) with `fds` as its pipes."""
        message = json.dumps({"config": config, "environment": environment}).encode()
        with self.lock:
            try:
                socket.send_fds(self.socket, [message], [fds[name] for name in ("requests", "replies", "status",
                                                                                  "output")])
                answer, pidfds, _, _ = socket.recv_fds(self.socket, 4096, 1)
            except OSError as error:
                raise SandboxError(f"the worker factory (zygote) did not answer: {error}") from None
        if not answer or len(pidfds) != 1:
            for fd in pidfds:
                os.close(fd)
            raise SandboxError("the worker factory (zygote) ended; see the messages above")
        return _Spawned(json.loads(answer)["pid"], pidfds[0])

    def keep_only(self, index: int) -> None:
        """In a forked grading process: ask on socket `index` from now on, and close the
        copies of the others (they belong to the other grading processes)."""
        self.owner = os.getpid()
        self.socket = self.sockets[index]
        for number, other in enumerate(self.sockets):
            if number != index:
                other.close()
        self.sockets = [self.socket]

    def let_go(self) -> None:
        """Close this process's copies of the sockets (other processes use the zygote)."""
        for each in self.sockets:
            each.close()

    def close(self) -> None:
        """Close this process's sockets; where this process started the zygote, also wait
        until it has ended (it ends once every process it serves has closed its socket)."""
        self.let_go()
        if self.starter == os.getpid():
            self.await_end()
        else:
            os.close(self.pidfd)

    def await_end(self) -> None:
        """Wait (up to 10 s, then kill) until the zygote has ended; reap it and remove its
        folder where this process started it."""
        if not select.select([self.pidfd], [], [], 10)[0]:
            signal.pidfd_send_signal(self.pidfd, signal.SIGKILL)
        os.close(self.pidfd)
        if self.starter == os.getpid():
            self.popen.wait()
            shutil.rmtree(self.home, ignore_errors=True)


_zygotes: dict[tuple[str, ...], _Zygote] = {}
_zygotes_lock = threading.Lock()
_started_ahead: list[_Zygote] = []  # for grading processes about to be forked (start_zygotes)


def _zygote(preload: tuple[str, ...]) -> _Zygote:
    """This process's zygote for `preload`, started on first use (and again if it ended)."""
    with _zygotes_lock:
        zygote = _zygotes.get(preload)
        if zygote is None or not zygote.usable:
            if zygote is not None and zygote.owner == os.getpid():
                zygote.close()
            zygote = _zygotes[preload] = _Zygote(preload)
        return zygote


def start_zygotes(count: int, preload=PRELOAD) -> None:
    """Start a zygote now for the `count` grading processes this process is about to
    fork (each takes its own socket with adopt_zygote): its imports, a second or more of
    CPU, then run while this process imports the grader, and only once for them all."""
    with _zygotes_lock:
        _started_ahead.append(_Zygote(tuple(preload), connections=count))


def adopt_zygote(index: int) -> None:
    """In forked grading process number `index`: use the zygote of start_zygotes, on the
    socket kept for this process."""
    with _zygotes_lock:
        for zygote in _started_ahead:
            if index < len(zygote.sockets):
                zygote.keep_only(index)
                _zygotes[zygote.preload] = zygote
            else:  # started for fewer processes: this one starts its own on first use
                zygote.close()
        _started_ahead.clear()


def release_zygotes() -> list[_Zygote]:
    """In the process that forked the grading processes: close its copies of the sockets
    of the zygotes started ahead and return them, for `wait_for_zygotes` once the
    processes are gone."""
    with _zygotes_lock:
        released, _started_ahead[:] = list(_started_ahead), []
    for zygote in released:
        zygote.let_go()
    return released


def wait_for_zygotes(zygotes: list[_Zygote]) -> None:
    """Reap released zygotes: each ends once the grading processes that used it are gone."""
    for zygote in zygotes:
        zygote.await_end()


@atexit.register
def close_zygotes() -> None:
    """End this process's zygotes (also those started ahead but never handed to a
    grading process); it runs at exit, and may run before."""
    with _zygotes_lock:
        ours = [zygote for zygote in _zygotes.values() if zygote.owner == os.getpid()]
        _zygotes.clear()
    for zygote in ours:
        zygote.close()
    wait_for_zygotes(release_zygotes())  # started ahead but never handed to a grading process


class _OutputDrain(threading.Thread):
    """Reads the worker's stdout+stderr pipe all the time, keeping the first `limit` bytes.

    Draining never stops, so a student who prints without end never blocks; bytes past
    the limit are only counted. `text()` first takes whatever is already in the pipe, so
    everything printed before a reply is in the output read after it. Once `seal()`ed
    (just before the grader kills the worker) it keeps draining but drops what comes:
    what a dying sandbox prints (a traceback of its killed init, say) is not the
    student's output.
    """

    def __init__(self, fd: int, limit: int):
        super().__init__(daemon=True, name="worker-output")
        os.set_blocking(fd, False)
        self.fd, self.limit = fd, limit
        self.kept = bytearray()
        self.cut = 0
        self.eof = self.stopping = self.sealed = False
        self.lock = threading.Lock()

    def run(self):
        while not self.eof and not self.stopping:
            select.select([self.fd], [], [], 0.5)
            with self.lock:
                self._read_available()

    def _read_available(self):
        while not self.eof:
            try:
                chunk = os.read(self.fd, 1 << 16)
            except BlockingIOError:
                return
            except OSError:
                chunk = b""
            if not chunk:
                self.eof = True
                return
            if self.sealed:
                continue
            room = max(0, self.limit - len(self.kept))
            self.kept += chunk[:room]
            self.cut += len(chunk) - min(room, len(chunk))

    def text(self, more_cut: int = 0) -> str:
        with self.lock:
            if not self.eof and not self.stopping:
                self._read_available()
            text = self.kept.decode("utf-8", "replace")
            cut = self.cut + more_cut
        return text + (f"\n[... {cut} bytes cut]" if cut else "")

    def seal(self):
        """Keep what is printed up to now, and nothing after."""
        with self.lock:
            if not self.eof and not self.stopping:
                self._read_available()
            self.sealed = True

    def stop(self):
        self.stopping = True
        self.join(timeout=2)


@contextlib.contextmanager
def on_cpus(cpus):
    """Run the calling thread on the CPUs `cpus` inside the block, then where it ran
    before. With None, or CPUs this process may not use, nothing changes. Affinity is
    per thread (other threads keep theirs), and a process started inside inherits it."""
    before, moved = os.sched_getaffinity(0), False
    if cpus:
        try:
            os.sched_setaffinity(0, cpus)
            moved = True
        except OSError:  # none of them is in this process's cpuset
            pass
    try:
        yield
    finally:
        if moved:
            os.sched_setaffinity(0, before)


# ---------------------------------------------------------------- the worker


class Worker:
    """A sandboxed process running one submission's code and answering the grader's requests.

    limits: what the worker may use (see Limits).
    protected_paths: paths checked hidden on top of default_protected_paths() (the grader
        adds the folders holding the submissions); nothing outside the allowlist exists
        inside anyway, and one that lies inside a bound folder is covered there.
    seed: random, numpy and torch are seeded with it before the first cell runs.
    name: the worker's name ("student", "reference"): its working folder and its messages.
    preload: modules imported before the student's code, so their import time is not the student's.
    cpu: the CPU the worker runs on once its libraries are imported (None: any). A request
        and its reply are two wake-ups; on one CPU each costs a few microseconds, across
        two CPUs of a virtual machine tens of them, so a grader keeps a worker on its own CPU.
    """

    def __init__(self, limits: Limits = Limits(), *, protected_paths=(), seed: int = 0, name: str = "student",
                 preload=PRELOAD, cpu: int | None = None):
        if not re.fullmatch(r"[A-Za-z0-9_-]+", name):
            raise ValueError(f"a worker name is letters, digits, - and _ only, not {name!r}")
        self.limits = limits
        self.protected_paths = _resolve([*default_protected_paths(), *protected_paths])
        self.seed = seed
        self.name = name
        self.preload = tuple(preload)
        self.cpu = cpu
        self.isolation = "not started"
        self.uid: int | None = None
        self.start_seconds: float | None = None
        self._process: _Process | None = None
        self._drain: _OutputDrain | None = None
        self._ended: WorkerError | None = None  # why the worker stopped answering
        self._closed = False
        self._next_id = 0
        self._buffer = bytearray()
        self._fds: dict[str, int] = {}
        self._fallback_folder: str | None = None
        self._worker_cut = 0
        self._started_at = 0.0
        self._hello: dict | None = None
        self._program_ran = False
        self._cell_count = 0  # the cells of its program, once start() has them
        self._lock = threading.Lock()
        self._busy = self._released = False
        self._group_problem: str | None = None

    # -------------------------------------------------------- life cycle

    def launch(self) -> None:
        """Start the process now; it imports the libraries while the caller does other work.

        `start` calls this itself; calling it early only hides the start-up time.
        """
        if self._process is not None:
            return
        if self._closed:
            raise SandboxError("this worker was closed")
        self._namespace_problem = namespace_problem()
        self.uid = _allocate_uid() if os.geteuid() == 0 else None
        if self._namespace_problem:
            self._warn_fallback()
        workdir = f"/tmp/{self.name}" if self._namespace_problem is None else self._make_fallback_folder()
        group = self._make_group()
        ours, theirs = _pipes()
        output, theirs["output"] = os.pipe()
        self._started_at = time.monotonic()
        try:
            popen = _zygote(self.preload).spawn(self._config(workdir, group), self._environment(workdir), theirs)
        except BaseException:
            for fd in [*ours.values(), output]:
                os.close(fd)
            if group is not None:
                group.remove()
            raise
        finally:
            for fd in theirs.values():
                os.close(fd)
        self._process = _Process(popen, namespaces=self._namespace_problem is None, group=group)
        self._finalizer = weakref.finalize(self, self._process.kill)
        self._fds = ours
        os.set_blocking(ours["requests"], False)
        self._drain = _OutputDrain(output, self.limits.output_bytes)
        self._drain.start()

    def _make_group(self) -> cgroups.Group | None:
        """The worker's control groups (None where the machine has none: the isolation line says why).

        Its cpuset holds only the CPU the worker is given (where this process may use that CPU)."""
        self._group_problem = cgroups.problem()
        cpu = self.cpu if self.cpu is not None and self.cpu in os.sched_getaffinity(0) else None
        try:
            group = cgroups.create(self.limits.memory_bytes, self.limits.processes, cpu)
        except OSError as error:
            self._group_problem = f"the kernel refused the worker's cgroup: {error.strerror or error}"
            warnings.warn(f"the {self.name} worker has per-process limits only ({self._group_problem})",
                          SandboxWarning, stacklevel=3)
            return None
        return group

    def _warn_fallback(self) -> None:
        """Never degrade silently: say what is missing, in a warning and later in `isolation`."""
        closed = _closed_to_others(needed_paths(self.preload)) if self.uid is not None else []
        if closed:
            self._namespace_problem += (f"; {closed[0]} is closed to other users, so modules not imported "
                                        "before the uid changes will fail to import")
        warnings.warn(f"the {self.name} worker runs WITHOUT namespaces ({self._namespace_problem}): "
                      "resource limits only, the protected folders are not hidden", SandboxWarning, stacklevel=3)

    def _config(self, workdir, group: cgroups.Group | None = None) -> dict:
        """What the worker's `run` (sandbox_worker.worker) needs to know."""
        return {
            "cgroup": list(group.folders) if group is not None else [],
            "isolate": self._namespace_problem is None,
            "uid": self.uid, "gid": self.uid,
            "root": None if self._namespace_problem else {
                **allowlist.worker_root(self.preload, tuple(self.protected_paths)),
                "files": allowlist.etc_files(self.uid, workdir)},
            "hide": self.protected_paths,
            "workdir": workdir,
            "folder_bytes": self.limits.folder_bytes,
            "limits": {field: getattr(self.limits, field) for field in
                       ("memory_bytes", "cpu_seconds", "file_bytes", "processes", "open_files", "output_bytes")},
            "preload": list(self.preload),
            "seed": self.seed,
            "cpu": self.cpu,
        }

    def _environment(self, workdir) -> dict[str, str]:
        """A clean environment: nothing of the grader's, one thread for the numeric libraries."""
        return {**CLEAN_ENVIRONMENT, "HOME": workdir, "TMPDIR": "/tmp" if self._namespace_problem is None else workdir}

    def _make_fallback_folder(self) -> str:
        self._fallback_folder = tempfile.mkdtemp(prefix=f"sandbox-{self.name}-")
        if self.uid is not None:
            os.chown(self._fallback_folder, self.uid, self.uid)
        return self._fallback_folder

    def start(self, cells: list[str], files: dict[str, bytes] | None = None) -> SetupReport:
        """Launch the worker (if not yet), put `files` in its working folder and run `cells`.

        Every cell runs, in order, in one namespace; a cell that raises is recorded in the
        report and the next one runs. Raises WorkerTimeout past Limits.setup_seconds and
        WorkerDied if the cells end the process; SandboxError if the sandbox cannot start.
        """
        began = time.monotonic()
        if not all(isinstance(cell, str) for cell in cells):
            raise TypeError("cells must be strings (code cell sources)")
        files = dict(files or {})
        for name, data in files.items():
            _check_file(name, data)
        if self._program_ran:
            raise SandboxError("start() runs the program once; use a new Worker for another")
        self.launch()
        self._cell_count = len(cells)  # what a cell index in the worker's error replies must be under
        deadline = began + self.limits.setup_seconds
        with self._in_flight():
            self._await_hello(deadline)
            for name, data in files.items():
                self._put_file(name, data, deadline)
            result = self._exchange({"op": "program", "cells": list(cells)}, deadline,
                                    "running the notebook's cells", self.limits.setup_seconds)
        errors = error_reports.cell_errors(result, len(cells))
        if errors is None:
            raise self._malformed("the program's report is malformed")
        self._program_ran = True
        return SetupReport(cell_errors=errors, output=self.output(),
                           seconds=time.monotonic() - began, start_seconds=self.start_seconds or 0.0)

    def _put_file(self, name, data, deadline) -> None:
        """Send one file in pieces, so a notebook of any size stays under the message cap."""
        pieces = [data[at:at + FILE_CHUNK_BYTES] for at in range(0, len(data), FILE_CHUNK_BYTES)] or [b""]
        for index, piece in enumerate(pieces):
            self._exchange({"op": "file", "name": name, "data": piece, "append": index > 0}, deadline,
                           f"copying {name} into the worker", self.limits.setup_seconds)

    def _await_hello(self, deadline) -> None:
        if self._hello is not None:
            return
        try:
            message = self._receive(deadline, "starting the worker", self.limits.setup_seconds)
        except WorkerError as error:
            raise SandboxError(f"the {self.name} worker did not start: {error.message}\n{self.output()[-2000:]}") \
                from None
        hello = message.get("hello") if isinstance(message, dict) else None
        if not isinstance(hello, dict) or "problem" in hello:
            self._stop(SandboxError("no hello"))
            problem = hello.get("problem") if isinstance(hello, dict) else "no hello message"
            raise SandboxError(f"the {self.name} worker did not start: {problem}\n{self.output()[-2000:]}")
        self._hello = hello
        self.start_seconds = time.monotonic() - self._started_at
        if self._process.namespaces:
            self._process.find_init()
        self.isolation = describe_isolation(hello, self._namespace_problem, self.limits,
                                            group=self._process.group, group_problem=self._group_problem)
        if self.uid is not None and hello.get("uid") != self.uid:
            self._stop(SandboxError("wrong uid"))
            raise SandboxError(f"the worker runs as uid {hello.get('uid')}, not {self.uid}")

    @property
    def alive(self) -> bool:
        """Whether the worker is running and answering."""
        return (self._process is not None and not self._closed and self._ended is None
                and self._process.popen.poll() is None)

    def close(self) -> None:
        """Kill the worker and everything it started; free its uid. Safe to call twice.

        It may be called from another thread while a request is waiting: the worker is
        killed at once, the request raises WorkerDied, and the pipes close after it.
        """
        with self._lock:
            if self._closed:
                return
            self._closed = True
            busy = self._busy
        if busy and self._process is not None:
            self._kill()
        else:
            self._release()

    def _release(self) -> None:
        """Kill, then free what the worker held: pipes, output thread, uid, fallback folder (once)."""
        with self._lock:
            if self._released:
                return
            self._released = True
        if self._process is not None:
            self._kill()
            self._finalizer.detach()
        if self._drain is not None:
            self._drain.stop()
            os.close(self._drain.fd)
        for fd in self._fds.values():
            os.close(fd)
        self._fds = {}
        if self.uid is not None:
            _release_uid(self.uid)
        if self._fallback_folder:
            shutil.rmtree(self._fallback_folder, ignore_errors=True)

    def __enter__(self) -> Worker:
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()

    def output(self) -> str:
        """What the worker printed so far (stdout and stderr), capped, with a note of what was cut."""
        if self._drain is None:
            return ""
        return self._drain.text(self._worker_cut)

    # -------------------------------------------------------- requests

    def request(self, op: dict, timeout: float) -> Any:
        """Send one request and return the decoded value of its reply.

        Raises StudentException (the worker stays usable), WorkerTimeout, WorkerDied or
        ProtocolError (the worker is then dead), wire.ProtocolError if `op` itself
        cannot be encoded, and ValueError if the worker rejects `op` as malformed.
        """
        if not isinstance(op, dict) or op.get("op") in ("program", "file"):
            raise ValueError("a request is a dict with an op other than 'program' and 'file'")
        if not self._program_ran and not self._closed:
            raise SandboxError("call start() before request()")
        with self._in_flight():
            return self._exchange(op, time.monotonic() + timeout, _describe_request(op), timeout)

    @contextlib.contextmanager
    def _in_flight(self):
        """Mark a request as waiting, so a close() from another thread leaves the pipes to it."""
        with self._lock:
            self._require_running()
            self._busy = True
        try:
            yield
        finally:
            with self._lock:
                self._busy = False
                closed = self._closed
            if closed:
                self._release()

    def _exchange(self, op, deadline, what, timeout) -> Any:
        """Send `op` with a fresh id and return the value of its reply."""
        self._next_id += 1
        message = {**op, "id": self._next_id}
        self._send(message, deadline, what, timeout)
        return self._result(self._receive(deadline, what, timeout), message)

    def _require_running(self) -> None:
        if self._closed:
            raise WorkerDied(f"the {self.name} worker was closed")
        if self._ended is not None:
            raise WorkerDied(f"the {self.name} worker is no longer running ({self._ended.message})",
                             self._ended.status if isinstance(self._ended, WorkerDied) else "error")
        if self._process is None:
            raise SandboxError("the worker was not started")

    def _send(self, message, deadline, what, timeout) -> None:
        line = memoryview(wire.dumps(message))  # before writing: a bad request leaves the worker intact
        fd = self._fds["requests"]
        while line:
            left = deadline - time.monotonic()
            if left <= 0:
                raise self._timed_out(what, timeout)
            select.select([], [fd], [], left)
            try:
                line = line[os.write(fd, line):]
            except BlockingIOError:
                continue
            except BrokenPipeError:
                raise self._died() from None

    def _receive(self, deadline, what, timeout) -> Any:
        """The next reply line, decoded; the worker's death or silence past `deadline` raises."""
        replies, status = self._fds["replies"], self._fds["status"]
        scanned = 0
        while (newline := self._buffer.find(b"\n", scanned)) < 0:
            scanned = len(self._buffer)
            if scanned > wire.MAX_MESSAGE_BYTES:
                raise self._malformed(f"a reply longer than {wire.MAX_MESSAGE_BYTES} bytes")
            left = deadline - time.monotonic()
            if left <= 0:
                raise self._timed_out(what, timeout)
            readable, _, _ = select.select([replies, status], [], [], left)
            if replies in readable:
                chunk = os.read(replies, 1 << 20)
                if not chunk:
                    raise self._died()
                self._buffer += chunk
            elif status in readable:
                raise self._died()  # the worker ended while a process it forked still holds the pipe
        line = bytes(self._buffer[:newline])
        del self._buffer[: newline + 1]
        try:
            return wire.loads(line)
        except wire.ProtocolError as error:
            raise self._malformed(str(error)) from None

    def _result(self, reply, message) -> Any:
        """The value of a reply, or the exception it stands for."""
        if not isinstance(reply, dict) or reply.get("id") != message["id"] or ("ok" in reply) == ("error" in reply):
            raise self._malformed("a reply that does not answer the request")
        cut = reply.get("cut", 0)
        if isinstance(cut, int) and not isinstance(cut, bool) and cut >= 0:
            self._worker_cut = cut
        if "ok" in reply:
            return reply["ok"]
        details = reply["error"]
        if not isinstance(details, dict) or not isinstance(details.get("message"), str):
            raise self._malformed("an error reply without a message")
        return self._raise(details, message)

    def _raise(self, details, request):
        """Raise the exception that the error reply `details` to `request` stands for; every
        field is checked and its text made safe first (see error_reports)."""
        kind, text = details.get("kind"), error_reports.error_text(details)
        where = error_reports.batch_position(details, request)
        if kind == "student":
            status = "memory" if details.get("memory") is True else "error"
            fields = error_reports.student_fields(details, self._cell_count)
            raise StudentException(error_reports.student_message(fields), status, **fields, **where)
        if kind == "missing":
            raise StudentException(text, "missing", **where)
        if kind == "unencodable":
            raise StudentException(f"the code returned a value the grader cannot read: {text}", "error", **where)
        if kind == "file":
            raise WorkerError(f"the submission's files could not be put in the worker's folder: {text}")
        if kind == "internal":
            raise StudentException(f"the worker could not handle the request: {text}", "error", **where)
        if kind == "bad_request":
            raise ValueError(f"the worker rejected the request: {text}")
        raise self._malformed(f"an error of unknown kind {str(kind)[:40]!r}")

    # -------------------------------------------------------- endings

    def _stop(self, reason: WorkerError | SandboxError) -> None:
        """Kill the worker and remember why it stopped answering."""
        self._ended = reason if isinstance(reason, WorkerError) else WorkerError(str(reason))
        self._kill()

    def _kill(self) -> None:
        """Kill every process of the worker; its output stays what it was until now."""
        if self._drain is not None:
            self._drain.seal()
        self._process.kill()

    def _timed_out(self, what, timeout) -> WorkerTimeout:
        error = WorkerTimeout(f"{what} did not finish within {timeout:g} s, so the worker was stopped")
        self._stop(error)
        return error

    def _malformed(self, detail) -> ProtocolError:
        error = ProtocolError(f"the worker's reply was malformed ({detail[:200]}); "
                              "the student's code may have written on the grader's pipe")
        self._stop(error)
        return error

    def _died(self) -> WorkerDied:
        """How the worker ended, read from its init's report on the status pipe."""
        try:
            self._process.popen.wait(timeout=5)
            error = _death(_read_status(self._fds["status"]), self.limits, self._process.oom_kills())
            if self._closed:
                error = WorkerDied(f"the {self.name} worker was closed while it was answering")
        except subprocess.TimeoutExpired:  # still running: the student's code closed the grader's pipe
            error = WorkerDied("the worker stopped answering: its end of the grader's pipe was closed")
        self._stop(error)
        return error


def _pipes() -> tuple[dict[str, int], dict[str, int]]:
    """Three pipes, as (the grader's ends, the worker's ends), each by name."""
    requests_r, requests_w = os.pipe()
    replies_r, replies_w = os.pipe()
    status_r, status_w = os.pipe()
    return ({"requests": requests_w, "replies": replies_r, "status": status_r},
            {"requests": requests_r, "replies": replies_w, "status": status_w})


def _read_status(fd) -> dict:
    """The init's exit record of the worker (see sandbox_worker.wire), or {}."""
    return wire.read_exit_record(fd)


def _death(report: dict, limits: Limits, oom_kills: int | None = None) -> WorkerDied:
    """A WorkerDied that says how the worker ended: a signal, the CPU limit, memory, an exit.

    oom_kills: the kernel's count of processes of the worker's cgroup it killed for memory
    (None without a cgroup: then a kill with a large peak is taken for one).
    """
    cpu = report.get("cpu_seconds") or 0.0
    rss = report.get("max_rss_bytes") or 0
    number = report.get("signal")
    if isinstance(number, int):
        name = _signal_name(number)
        if number == signal.SIGXCPU or number == signal.SIGKILL and cpu >= limits.cpu_seconds - 1:
            return WorkerDied(f"the worker used up its CPU time ({limits.cpu_seconds} s) and was killed ({name})",
                              signal=number)
        if number == signal.SIGKILL and oom_kills:
            return WorkerDied(f"the worker's processes together ran out of memory ({_size(limits.memory_bytes)} "
                              f"for the whole worker) and the kernel killed it ({name})", "memory", signal=number)
        if number in (signal.SIGKILL, signal.SIGABRT, signal.SIGSEGV, signal.SIGBUS) and oom_kills is None \
                and rss >= limits.memory_bytes // 2:
            return WorkerDied(f"the worker ran out of memory and was killed ({name}; peak "
                              f"{rss / MiB:.0f} MiB of {limits.memory_bytes / MiB:.0f} MiB)", "memory", signal=number)
        return WorkerDied(f"the worker was killed by signal {name}", signal=number)
    code = report.get("exit_code")
    if code == WORKER_CRASHED:
        return WorkerDied(f"the worker's own code failed (exit status {code}); see its output", exit_code=code)
    if isinstance(code, int):
        return WorkerDied(f"the student's code ended the worker process (exit status {code}, as with os._exit)",
                          exit_code=code)
    return WorkerDied("the worker ended unexpectedly")


def _signal_name(number) -> str:
    try:
        return signal.Signals(number).name
    except ValueError:
        return f"signal {number}"


def _check_file(name, data) -> None:
    """A file for the working folder: a relative path without `..`, and bytes."""
    if not wire.is_file_name(name):
        raise ValueError(f"a file name must be a relative path without '..', not {name!r}")
    if not isinstance(data, bytes):
        raise TypeError(f"the content of {name} must be bytes")


def _describe_request(op) -> str:
    """A short, student-readable name for a request: `call get_action`, `new QLearning`."""
    kind = op.get("op")
    target = op.get("method") or op.get("class") or op.get("name") or op.get("attribute")
    if kind == "batch" and isinstance(op.get("ops"), list):
        return f"a batch of {len(op['ops'])} requests"
    return " ".join(str(part) for part in (kind, target) if part)[:80] or "the request"


def _size(nbytes: int) -> str:
    for unit, size in (("GiB", GiB), ("MiB", MiB), ("KiB", KiB)):
        if nbytes >= size and nbytes % size == 0:
            return f"{nbytes // size} {unit}"
    return f"{nbytes} bytes"


def describe_isolation(hello: dict, problem: str | None, limits: Limits, *, group: cgroups.Group | None = None,
                       group_problem: str | None = None) -> str:
    """What was in force, from the worker's own report: namespaces, uid, hidden paths, limits.

    group: the worker's control groups (None: the limits are rlimits only, for `group_problem`).
    """
    parts = []
    if hello.get("namespaces"):
        parts.append("private mount, network, IPC and pid namespaces")
    else:
        parts.append(f"NO namespaces ({problem}): protected folders are readable, network is open")
    uid = hello.get("uid")
    parts.append(f"uid {uid}" + (" (root!)" if uid == 0 else "") +
                 ("; no capabilities" if hello.get("capabilities") == 0 else "") +
                 ("; no_new_privs" if hello.get("no_new_privs") else "") +
                 (f"; seccomp: {hello['seccomp']}" if hello.get("seccomp") else "; NO seccomp filter"))
    if hello.get("namespaces"):
        parts.append(allowlist.describe_root(hello))
    parts.append(_describe_limits(hello, limits, group, group_problem))
    return "; ".join(parts)


def _describe_limits(hello: dict, limits: Limits, group: cgroups.Group | None, group_problem: str | None) -> str:
    """The "limits:" part of the isolation line: the cgroup's (for the worker as a whole),
    or "rlimits only" and why, then each process's as the worker read them back."""
    rlimits = hello.get("limits", {})  # as the worker read them back with getrlimit
    per_process = ", ".join([
        f"cpu {rlimits.get('RLIMIT_CPU')} s", f"file size {_size(rlimits.get('RLIMIT_FSIZE', 0))}",
        f"processes {rlimits.get('RLIMIT_NPROC')} of its uid", f"open files {rlimits.get('RLIMIT_NOFILE')}",
        f"output {_size(limits.output_bytes)}"])
    address_space = _size(rlimits.get("RLIMIT_AS", 0))
    if group is None:
        return f"limits: rlimits only ({group_problem}): memory {address_space} per process, {per_process}"
    whole = f"cgroup {group.version} memory {_size(limits.memory_bytes)} for the whole worker, pids {limits.processes}"
    if group.has_cpuset:
        whole += f", cpuset CPU {hello.get('cpu')}"
    return f"limits: {whole}; per process: address space {address_space}, {per_process}"
