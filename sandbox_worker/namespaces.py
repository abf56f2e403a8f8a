"""The worker's namespaces: new mount, IPC, network and pid namespaces, and dying with its parent."""

import os
import select
import signal

from .libc import MS_NODEV, MS_NOEXEC, MS_NOSUID, MS_PRIVATE, MS_REC, PR_SET_PDEATHSIG, libc, mount, unshare

CLONE_NEWNS, CLONE_NEWIPC, CLONE_NEWPID, CLONE_NEWNET = 0x00020000, 0x08000000, 0x20000000, 0x40000000
WORKER_NAMESPACES = CLONE_NEWNS | CLONE_NEWIPC | CLONE_NEWNET | CLONE_NEWPID
"""The namespaces a worker gets; `probe` asks for exactly these."""


def probe() -> str | None:
    """Try to enter the worker's namespaces (in a throwaway process); why they are refused, or None."""
    try:
        unshare(WORKER_NAMESPACES)
    except OSError as error:
        return error.strerror  # "unshare: " and the reason
    return None


def enter_namespaces(fds) -> None:
    """New mount, IPC, network and pid namespaces, as `unshare --fork --kill-child
    --mount-proc` gives them: this process stays outside and waits; its child, pid 1
    inside, gets its own /proc and returns to run the worker. `fds` are the grader's
    pipes, which the process outside closes."""
    unshare(WORKER_NAMESPACES)
    outside = os.pidfd_open(os.getpid())  # its pid means nothing inside the new namespace
    child = os.fork()
    if child:
        os.close(outside)
        for fd in [*fds, 0, 1, 2]:
            os.close(fd)  # only the namespace's processes hold the grader's pipes
        _, status = os.waitpid(child, 0)
        os._exit(os.waitstatus_to_exitcode(status) & 0xFF)
    die_with_parent(pidfd=outside)  # --kill-child: gone when the outside one is
    os.close(outside)
    mount(None, "/", None, MS_REC | MS_PRIVATE)
    mount("proc", "/proc", "proc", MS_NOSUID | MS_NODEV | MS_NOEXEC)


def die_with_parent(pid=None, pidfd=None) -> None:
    """SIGKILL this process when its parent ends: the parent is `pid`, or the process of
    `pidfd` where the parent lies outside this process's pid namespace. If the parent
    ended before the request took effect, end now."""
    libc().prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    gone = os.getppid() != pid if pidfd is None else bool(select.select([pidfd], [], [], 0)[0])
    if gone:
        os._exit(0)
