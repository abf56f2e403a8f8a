"""A control group per worker: memory and processes limited for the worker as a whole.

Resource limits (setrlimit) count per process (address space) or per uid (processes):
three children holding 1 GiB each stand at 3 GiB under a "2 GiB" RLIMIT_AS. A control
group counts every process of the worker together, and the kernel's out-of-memory
killer acts inside it, counting its kills where the grader can read them.

    group = create(memory_bytes=2 * GiB, processes=64, cpu=1)   # as root, before the worker runs
    # the worker's first process writes its pid into each of group.folders' cgroup.procs
    group.oom_kills()                                            # how many of its processes the kernel killed
    group.remove()                                               # once its processes are gone

Two layouts are supported, found once per process (`support`):
- cgroup v2 (one hierarchy, usually at /sys/fs/cgroup) where the grader's own group can
  hand the memory and pids controllers to a child: memory.max, memory.swap.max, pids.max,
  cpuset.cpus where the cpuset controller is there too; kills in memory.events.
- cgroup v1 (one hierarchy per controller, /sys/fs/cgroup/memory, .../pids, .../cpuset):
  memory.limit_in_bytes and memory.memsw.limit_in_bytes (no swap either), pids.max,
  cpuset.cpus and cpuset.mems; kills in memory.oom_control's `oom_kill`.
Each worker's groups are children of the grader's own groups, so whatever limits the
grader itself also limits its workers. Where neither layout can be had, `support` is
None and `problem` says why: the worker then has its rlimits only, and says so.
"""

from __future__ import annotations

import dataclasses
import errno
import functools
import os
import secrets
import time

PREFIX = "autograder-"  # every group this module makes is named PREFIX + grader pid + a random suffix


@dataclasses.dataclass(frozen=True)
class Support:
    """Where this process can make groups.

    version: "v1" or "v2".
    bases: controller name -> the folder new groups for it go in ("memory", "pids", and
        "cpuset" where available). In v2 every controller has the same folder.
    roots: controller name -> where its hierarchy is mounted.
    """

    version: str
    bases: dict[str, str]
    roots: dict[str, str]


@dataclasses.dataclass
class Group:
    """One worker's control groups: one folder in v2, one per controller in v1.

    folders: the folders the worker's first process joins (writing its pid into each
        folder's cgroup.procs); every process it starts is then in them too.
    memory_folder: the one of them whose files count memory.
    has_cpuset: whether the group holds its processes on one CPU.
    """

    version: str
    folders: tuple[str, ...]
    memory_folder: str
    has_cpuset: bool = False

    def oom_kills(self) -> int:
        """How many processes of the group the kernel's out-of-memory killer killed (0 if unknown).

        v2 counts them in memory.events; v1 in memory.oom_control (some kernels also have
        a v1 memory.events), so v1 takes the larger of the two."""
        names = ["memory.events"] if self.version == "v2" else ["memory.oom_control", "memory.events"]
        return max(_counter(os.path.join(self.memory_folder, name), "oom_kill") for name in names)

    def remove(self, seconds: float = 5.0) -> bool:
        """Remove the folders once their processes are gone (retrying up to `seconds` while
        the kernel still counts a dying process in them). True if none is left; False if
        one stays, busy past `seconds` or refused (an empty group costs the kernel little)."""
        deadline = time.monotonic() + seconds
        left = list(self.folders)
        while True:
            busy = []
            for folder in left:
                try:
                    os.rmdir(folder)
                except FileNotFoundError:
                    pass
                except OSError as error:
                    if error.errno != errno.EBUSY:
                        return False
                    busy.append(folder)
            if not busy:
                return True
            if time.monotonic() > deadline:
                return False
            left = busy
            time.sleep(0.02)


def _counter(path: str, key: str) -> int:
    """The number after `key` in a flat-keyed kernel file ("oom_kill 3"), 0 if absent."""
    try:
        with open(path) as file:
            for line in file:
                name, _, value = line.partition(" ")
                if name == key:
                    return int(value)
    except (OSError, ValueError):
        pass
    return 0


# ---------------------------------------------------------------- what the machine has


def _mounts() -> list[tuple[str, str, set[str]]]:
    """(mount point, file system type, super options) of each cgroup mount."""
    found = []
    with open("/proc/self/mountinfo") as table:
        for line in table:
            before, _, after = line.partition(" - ")
            fields, tail = before.split(), after.split()
            if len(fields) > 4 and len(tail) > 2 and tail[0] in ("cgroup", "cgroup2"):
                found.append((fields[4], tail[0], set(tail[2].split(","))))
    return found


def _own_paths() -> dict[str, str]:
    """This process's group in each hierarchy: controller name (or "" for v2) -> path."""
    paths = {}
    with open("/proc/self/cgroup") as table:
        for line in table:
            _, controllers, path = line.rstrip("\n").split(":", 2)
            for controller in controllers.split(","):
                paths[controller] = path
    return paths


def _read(path: str) -> str:
    with open(path) as file:
        return file.read().strip()


def _write(path: str, value: str) -> None:
    with open(path, "w") as file:
        file.write(value)


def _find_v2(mounts, own) -> tuple[Support | None, str]:
    """cgroup v2 where memory and pids can be had for a child group, or why not.

    The workers' groups go under the grader's own group where it can hand them the
    controllers. Where it cannot, because processes live in it (v2 lets only a group
    without processes of its own hand controllers down), they go beside it, under its
    parent: the parent hands them down already, or the grader's group would not have them.
    """
    points = [point for point, kind, _ in mounts if kind == "cgroup2"]
    if not points or "" not in own:
        return None, "no cgroup v2 hierarchy"
    base = os.path.normpath(os.path.join(points[0], own[""].lstrip("/")))
    try:
        available = set(_read(os.path.join(base, "cgroup.controllers")).split())
    except OSError as error:
        return None, f"cgroup v2 unreadable ({error.strerror})"
    if not {"memory", "pids"} <= available:
        return None, "cgroup v2 has no memory and pids controllers here"
    wanted = [name for name in ("memory", "pids", "cpuset") if name in available]
    try:
        _write(os.path.join(base, "cgroup.subtree_control"), " ".join(f"+{name}" for name in wanted))
    except OSError as error:
        if error.errno != errno.EBUSY or os.path.normpath(points[0]) == base:
            return None, f"cgroup v2 cannot hand its controllers to a child group ({error.strerror})"
        base = os.path.dirname(base)
    return Support("v2", {name: base for name in wanted}, {name: points[0] for name in wanted}), ""


def _find_v1(mounts, own) -> tuple[Support | None, str]:
    """cgroup v1 hierarchies for memory and pids (cpuset too, where mounted), or why not."""
    bases, roots = {}, {}
    for point, kind, options in mounts:
        for name in ("memory", "pids", "cpuset"):
            if kind == "cgroup" and name in options and name in own:
                bases[name], roots[name] = os.path.normpath(os.path.join(point, own[name].lstrip("/"))), point
    missing = [name for name in ("memory", "pids") if name not in bases]
    if missing:
        return None, f"no cgroup v1 {' or '.join(missing)} hierarchy"
    if not all(os.access(base, os.W_OK) for base in bases.values()):
        return None, "the cgroup v1 folders are not writable (the grader is not root?)"
    return Support("v1", bases, roots), ""


@functools.cache
def _found() -> tuple[Support | None, str]:
    if os.geteuid() != 0:
        return None, "the grader is not running as root"
    try:
        mounts, own = _mounts(), _own_paths()
    except OSError as error:
        return None, f"cgroups unreadable ({error.strerror})"
    v2, why_not_v2 = _find_v2(mounts, own)
    if v2 is not None:
        return v2, ""
    v1, why_not_v1 = _find_v1(mounts, own)
    return (v1, "") if v1 is not None else (None, f"{why_not_v2}; {why_not_v1}")


def support() -> Support | None:
    """Where this process makes its workers' groups, or None where it cannot (found once)."""
    return _found()[0]


def problem() -> str | None:
    """Why there are no cgroups for the workers, or None where there are."""
    return _found()[1] or None


# ---------------------------------------------------------------- one worker's group


def create(memory_bytes: int, processes: int, cpu: int | None = None) -> Group | None:
    """A new group with these limits (and on CPU `cpu` alone, where a cpuset controller is
    there), or None where `support()` is None. Raises OSError if the kernel refuses a
    limit; nothing is left behind then."""
    found = support()
    if found is None:
        return None
    name = f"{PREFIX}{os.getpid()}-{secrets.token_hex(8)}"  # unique without a counter to keep
    controllers = ["memory", "pids"] + (["cpuset"] if cpu is not None and "cpuset" in found.bases else [])
    folders = list(dict.fromkeys(os.path.join(found.bases[controller], name) for controller in controllers))
    group = Group(found.version, tuple(folders), os.path.join(found.bases["memory"], name), "cpuset" in controllers)
    made = []
    try:
        for folder in folders:
            os.mkdir(folder, 0o755)
            made.append(folder)
        _limit(group, found, name, memory_bytes, processes, cpu if "cpuset" in controllers else None)
    except OSError:
        Group(found.version, tuple(made), group.memory_folder).remove(seconds=0)
        raise
    return group


def _limit(group: Group, found: Support, name: str, memory_bytes: int, processes: int, cpu: int | None) -> None:
    """Write the limits into a fresh group's files."""

    def folder(controller):
        return os.path.join(found.bases[controller], name)

    if found.version == "v2":
        _write(os.path.join(folder("memory"), "memory.max"), str(memory_bytes))
        _write_if_there(os.path.join(folder("memory"), "memory.swap.max"), "0")
        _write(os.path.join(folder("pids"), "pids.max"), str(processes))
    else:
        _write(os.path.join(folder("memory"), "memory.limit_in_bytes"), str(memory_bytes))
        _write_if_there(os.path.join(folder("memory"), "memory.memsw.limit_in_bytes"), str(memory_bytes))
        _write(os.path.join(folder("pids"), "pids.max"), str(processes))
    if cpu is not None:
        if found.version == "v1":  # a v1 cpuset starts with no memory nodes, and takes no process so
            parent = found.bases["cpuset"]
            _write(os.path.join(folder("cpuset"), "cpuset.mems"), _read(os.path.join(parent, "cpuset.mems")))
        _write(os.path.join(folder("cpuset"), "cpuset.cpus"), str(cpu))


def _write_if_there(path: str, value: str) -> None:
    """Write a limit the kernel may not have (swap accounting can be off)."""
    if os.path.exists(path):
        _write(path, value)


def folders_of(pid: int) -> list[str]:
    """The folders of the groups this module made (for any grader) that process `pid` is in."""
    found = support()
    if found is None:
        return []
    folders = set()
    with open(f"/proc/{pid}/cgroup") as table:
        for line in table:
            _, controllers, path = line.rstrip("\n").split(":", 2)
            if not os.path.basename(path).startswith(PREFIX) or (controllers == "") != (found.version == "v2"):
                continue
            for name in ["memory"] if found.version == "v2" else controllers.split(","):
                if name in found.roots:
                    folders.add(os.path.join(found.roots[name], path.lstrip("/")))
    return sorted(folders)
