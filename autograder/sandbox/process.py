"""Ending a worker: killing its whole process tree, then removing its control groups."""

from __future__ import annotations

import os
import signal
import subprocess
import threading
import time

from . import cgroups


class WorkerProcess:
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
