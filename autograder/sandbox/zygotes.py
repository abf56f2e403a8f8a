"""The zygotes: processes that fork every worker, and the `Zygotes` object that owns this process's ones.

A zygote has imported the libraries a worker preloads once, so a new worker costs a fork,
not a fresh interpreter and its imports. One `Zygotes` object per grader command owns them, and
whoever starts workers is handed it:

    with Zygotes() as zygotes:
        zygotes.start_ahead(2, preload)       # before forking two grading processes
        ...                                   # in grading process i: zygotes.adopt(i)
        with Worker(zygotes=zygotes) as worker:
            ...

It also holds the process's `Uids`, so that the uids of its workers are claimed in one place.
"""

from __future__ import annotations

import json
import os
import select
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import weakref

from ..errors import SandboxError
from .limits import CLEAN_ENVIRONMENT, PRELOAD
from .uids import Uids


class Spawned:
    """A process the zygote forked, watched and killed through a pidfd: the part of
    subprocess.Popen that `WorkerProcess` and `Worker` use. It is the zygote's child, not the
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


class Zygote:
    """The process that forks every worker (sandbox_worker.zygote's `serve_zygote`): it has
    imported the libraries in `preload` once, so a new worker costs a fork, not a fresh
    interpreter and its imports. It runs only the worker script's own code, never a student's.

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
                stdin=subprocess.DEVNULL,
                pass_fds=theirs,
                cwd="/",
                start_new_session=True,
                env={**CLEAN_ENVIRONMENT, "HOME": self.home, "TMPDIR": self.home},
            )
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

    def spawn(self, config: dict, environment: dict, fds: dict[str, int]) -> Spawned:
        """Fork a worker that runs sandbox_worker.worker.run(config) with `fds` as its pipes."""
        message = json.dumps({"config": config, "environment": environment}).encode()
        with self.lock:
            try:
                socket.send_fds(
                    self.socket, [message], [fds[name] for name in ("requests", "replies", "status", "output")]
                )
                answer, pidfds, _, _ = socket.recv_fds(self.socket, 4096, 1)
            except OSError as error:
                raise SandboxError(f"the worker factory (zygote) did not answer: {error}") from None
        if not answer or len(pidfds) != 1:
            for fd in pidfds:
                os.close(fd)
            raise SandboxError("the worker factory (zygote) ended; see the messages above")
        return Spawned(json.loads(answer)["pid"], pidfds[0])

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


class Zygotes:
    """This process's zygotes, one per set of preloaded libraries, and its `Uids`; the owner closes them.

    A zygote for a `preload` starts on first use (`serving`), or ahead of time for grading
    processes about to be forked (`start_ahead`, then `adopt` in each and `release` in
    the parent). `close` ends those this process owns; nothing ends them at exit.
    """

    def __init__(self, uids: Uids | None = None):
        self.uids = uids if uids is not None else Uids()
        self._serving: dict[tuple[str, ...], Zygote] = {}
        self._ahead: list[Zygote] = []  # for grading processes about to be forked (start_ahead)
        self._lock = threading.Lock()

    def __enter__(self) -> Zygotes:
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()

    @property
    def started_ahead(self) -> tuple[Zygote, ...]:
        """The zygotes started ahead and not yet adopted or released."""
        return tuple(self._ahead)

    def serving(self, preload: tuple[str, ...]) -> Zygote:
        """This process's zygote for `preload`, started on first use (and again if it ended)."""
        with self._lock:
            zygote = self._serving.get(preload)
            if zygote is None or not zygote.usable:
                if zygote is not None and zygote.owner == os.getpid():
                    zygote.close()
                zygote = self._serving[preload] = Zygote(preload)
            return zygote

    def start_ahead(self, count: int, preload=PRELOAD) -> None:
        """Start a zygote now for the `count` grading processes this process is about to
        fork (each takes its own socket with `adopt`): its imports then run while this
        process imports the grader, and only once for them all."""
        with self._lock:
            self._ahead.append(Zygote(tuple(preload), connections=count))

    def adopt(self, index: int) -> None:
        """In forked grading process number `index`: use the zygote of `start_ahead`, on the
        socket kept for this process."""
        with self._lock:
            for zygote in self._ahead:
                if index < len(zygote.sockets):
                    zygote.keep_only(index)
                    self._serving[zygote.preload] = zygote
                else:  # started for fewer processes: this one starts its own on first use
                    zygote.close()
            self._ahead.clear()

    def release(self) -> list[Zygote]:
        """In the process that forked the grading processes: close its copies of the sockets
        of the zygotes started ahead and return them, for `wait_for` once the processes
        are gone."""
        with self._lock:
            released, self._ahead = self._ahead, []
        for zygote in released:
            zygote.let_go()
        return released

    def close(self) -> None:
        """End this process's zygotes (also those started ahead but never handed to a
        grading process). Safe to call twice."""
        with self._lock:
            ours = [zygote for zygote in self._serving.values() if zygote.owner == os.getpid()]
            self._serving.clear()
        for zygote in ours:
            zygote.close()
        wait_for(self.release())  # started ahead but never handed to a grading process


def wait_for(zygotes: list[Zygote]) -> None:
    """Reap released zygotes: each ends once the grading processes that used it are gone."""
    for zygote in zygotes:
        zygote.await_end()
