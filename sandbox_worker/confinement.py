"""Confinement of the worker process: resource limits, no_new_privs, its CPU, seccomp, an unprivileged uid."""

import ctypes
import os
import resource

from .libc import PR_SET_NO_NEW_PRIVS, libc
from .seccomp import install_seccomp

RLIMITS_REPORTED = ("RLIMIT_AS", "RLIMIT_CPU", "RLIMIT_FSIZE", "RLIMIT_NPROC", "RLIMIT_NOFILE")


def confine(config) -> dict:
    """Resource limits, no_new_privs, the CPU, the seccomp filter, the unprivileged uid and
    the working folder; returns the facts of it for the hello.

    The limits come first, while we may still lower the hard limits and before the uid
    changes; the uid changes last, since afterwards nothing can be raised again. The
    limits of the worker as a whole (memory, processes, the cpuset) are its control
    groups', joined when the zygote forked it; RLIMIT_AS stays per process, so that one
    allocation too large for the worker fails with a MemoryError the student can read
    rather than a kill.
    """
    set_limits(config["limits"])
    if libc().prctl(PR_SET_NO_NEW_PRIVS, 1, 0, 0, 0) != 0:
        raise OSError(ctypes.get_errno(), "prctl(PR_SET_NO_NEW_PRIVS)")
    pinned = pin_to_cpu(config.get("cpu"))  # before the filter, which refuses sched_setaffinity
    seccomp = install_seccomp()
    if config["uid"] is not None:
        os.setgroups([])
        os.setgid(config["gid"])
        os.setuid(config["uid"])
    os.chdir(config["workdir"])
    for fd in (config["fds"]["requests"], config["fds"]["replies"]):
        os.set_inheritable(fd, False)  # the student's subprocesses do not get the grader's pipes
    return {
        "uid": os.getuid(),
        "gid": os.getgid(),
        "groups": os.getgroups(),
        "no_new_privs": no_new_privs(),
        "capabilities": effective_capabilities(),
        "seccomp": seccomp,
        "cpu": pinned,
        "limits": {name: resource.getrlimit(getattr(resource, name))[0] for name in RLIMITS_REPORTED},
    }


def set_limits(limits) -> None:
    """The resource limits of `limits` (soft and hard), no core files, and the first place
    in the out-of-memory killer's line."""
    cpu = limits["cpu_seconds"]
    for name, soft, hard in (
        ("RLIMIT_AS", limits["memory_bytes"], limits["memory_bytes"]),
        ("RLIMIT_CPU", cpu, cpu + 2),  # SIGXCPU at the soft limit, SIGKILL two seconds later
        ("RLIMIT_FSIZE", limits["file_bytes"], limits["file_bytes"]),
        ("RLIMIT_NPROC", limits["processes"], limits["processes"]),
        ("RLIMIT_NOFILE", limits["open_files"], limits["open_files"]),
        ("RLIMIT_CORE", 0, 0),
    ):
        resource.setrlimit(getattr(resource, name), (soft, hard))
    try:  # let the kernel's out-of-memory killer pick the student's processes first
        with open("/proc/self/oom_score_adj", "w") as adjust:
            adjust.write("1000")
    except OSError:
        pass


def pin_to_cpu(cpu):
    """Run on `cpu` from now on (the grader's thread runs there too, so a request and
    its reply never wait for another CPU to wake up); returns the CPU, or None."""
    if cpu is None or cpu not in os.sched_getaffinity(0):
        return None
    os.sched_setaffinity(0, {cpu})
    return cpu


def no_new_privs():
    """Whether the kernel reports no_new_privs set for this process."""
    return status_field("NoNewPrivs") == "1"


def effective_capabilities():
    """The effective capability mask (0 once root's uid is gone), or None if unknown."""
    value = status_field("CapEff")
    return int(value, 16) if value else None


def status_field(name):
    """The value of field `name` in /proc/self/status, or None."""
    with open("/proc/self/status") as status:
        for line in status:
            key, _, value = line.partition(":")
            if key == name:
                return value.strip()
    return None
