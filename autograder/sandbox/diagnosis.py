"""The diagnosis: how a dead worker ended (from its init's status record), and the isolation line of a live one."""

from __future__ import annotations

import signal

from sandbox_worker import wire

from ..errors import WorkerDied
from . import allowlist, cgroups
from .limits import GiB, KiB, Limits, MiB


def death(report: dict, limits: Limits, oom_kills: int | None = None, *, origin: str | None = None) -> WorkerDied:
    """A WorkerDied that says how the worker ended: a signal, the CPU limit, memory, an exit.

    oom_kills: the kernel's count of processes of the worker's cgroup it killed for memory
    (None without a cgroup: then a kill with a large peak is taken for one).
    origin: whose worker it was (see errors.WorkerError).
    """
    cpu = report.get("cpu_seconds") or 0.0
    rss = report.get("max_rss_bytes") or 0
    number = report.get("signal")
    if isinstance(number, int):
        name = _signal_name(number)
        if number == signal.SIGXCPU or number == signal.SIGKILL and cpu >= limits.cpu_seconds - 1:
            return WorkerDied(
                f"the worker used up its CPU time ({limits.cpu_seconds} s) and was killed ({name})",
                signal=number,
                origin=origin,
            )
        if number == signal.SIGKILL and oom_kills:
            return WorkerDied(
                f"the worker's processes together ran out of memory ({size(limits.memory_bytes)} "
                f"for the whole worker) and the kernel killed it ({name})",
                "memory",
                signal=number,
                origin=origin,
            )
        if (
            number in (signal.SIGKILL, signal.SIGABRT, signal.SIGSEGV, signal.SIGBUS)
            and oom_kills is None
            and rss >= limits.memory_bytes // 2
        ):
            return WorkerDied(
                f"the worker ran out of memory and was killed ({name}; peak "
                f"{rss / MiB:.0f} MiB of {limits.memory_bytes / MiB:.0f} MiB)",
                "memory",
                signal=number,
                origin=origin,
            )
        return WorkerDied(f"the worker was killed by signal {name}", signal=number, origin=origin)
    code = report.get("exit_code")
    if code == wire.WORKER_CRASHED:  # the worker's own code failed, not the student's
        return WorkerDied(
            f"the worker's own code failed (exit status {code}); see its output", exit_code=code, origin=origin
        )
    if isinstance(code, int):
        return WorkerDied(
            f"the student's code ended the worker process (exit status {code}, as with os._exit)",
            exit_code=code,
            origin=origin,
        )
    return WorkerDied("the worker ended unexpectedly", origin=origin)


def _signal_name(number) -> str:
    try:
        return signal.Signals(number).name
    except ValueError:
        return f"signal {number}"


def size(nbytes: int) -> str:
    """`nbytes` in words: "2 GiB", "64 KiB", or "1000 bytes"."""
    for unit, step in (("GiB", GiB), ("MiB", MiB), ("KiB", KiB)):
        if nbytes >= step and nbytes % step == 0:
            return f"{nbytes // step} {unit}"
    return f"{nbytes} bytes"


def describe_isolation(
    hello: dict,
    problem: str | None,
    limits: Limits,
    *,
    group: cgroups.Group | None = None,
    group_problem: str | None = None,
) -> str:
    """What was in force, from the worker's own report: namespaces, uid, hidden paths, limits.

    group: the worker's control groups (None: the limits are rlimits only, for `group_problem`).
    """
    parts = []
    if hello.get("namespaces"):
        parts.append("private mount, network, IPC and pid namespaces")
    else:
        parts.append(f"NO namespaces ({problem}): protected folders are readable, network is open")
    uid = hello.get("uid")
    parts.append(
        f"uid {uid}"
        + (" (root!)" if uid == 0 else "")
        + ("; no capabilities" if hello.get("capabilities") == 0 else "")
        + ("; no_new_privs" if hello.get("no_new_privs") else "")
        + (f"; seccomp: {hello['seccomp']}" if hello.get("seccomp") else "; NO seccomp filter")
    )
    if hello.get("namespaces"):
        parts.append(allowlist.describe_root(hello))
    parts.append(_describe_limits(hello, limits, group, group_problem))
    return "; ".join(parts)


def _describe_limits(hello: dict, limits: Limits, group: cgroups.Group | None, group_problem: str | None) -> str:
    """The "limits:" part of the isolation line: the cgroup's (for the worker as a whole),
    or "rlimits only" and why, then each process's as the worker read them back."""
    rlimits = hello.get("limits", {})  # as the worker read them back with getrlimit
    per_process = ", ".join(
        [
            f"cpu {rlimits.get('RLIMIT_CPU')} s",
            f"file size {size(rlimits.get('RLIMIT_FSIZE', 0))}",
            f"processes {rlimits.get('RLIMIT_NPROC')} of its uid",
            f"open files {rlimits.get('RLIMIT_NOFILE')}",
            f"output {size(limits.output_bytes)}",
        ]
    )
    address_space = size(rlimits.get("RLIMIT_AS", 0))
    if group is None:
        return f"limits: rlimits only ({group_problem}): memory {address_space} per process, {per_process}"
    whole = f"cgroup {group.version} memory {size(limits.memory_bytes)} for the whole worker, pids {limits.processes}"
    if group.has_cpuset:
        whole += f", cpuset CPU {hello.get('cpu')}"
    return f"limits: {whole}; per process: address space {address_space}, {per_process}"
