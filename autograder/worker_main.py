"""The student worker: runs a submission's code cells in a sandbox and answers the grader's calls.

This file is a standalone script. It must not import the autograder package: that folder
is exactly what the sandbox hides from the student. The grader (autograder/sandbox.py)
reads its source, and protocol.py's, *before* any isolation and starts it as the
*zygote*, one process for all the grading processes of a command:

    python -I -B -c <this source> --zygote <settings JSON>

The zygote imports the heavy libraries (numpy, matplotlib, rlcourse, and torch for the
assignments that use it) once, as the grader's user, runs no student code ever, and
forks one process per worker a grading process asks for, on a socket of that process's
own that also carries the worker's pipes. A fork costs milliseconds where importing
torch costs seconds of CPU. The forked process joins the worker's control groups
(memory and processes counted for the worker as a whole), dies with the zygote, and the
zygote kills it when the grading process that asked for it is gone. Then (like
`unshare --fork`) it leaves the grader's session, enters new mount, network, IPC and pid
namespaces and forks again; that child is pid 1 of the new pid namespace, mounts its
own /proc, and goes on as below. The encoding comes as protocol.py's source in the
zygote's settings and is loaded as a module once, in the zygote, so grader and worker
share one copy of it.

What happens, in order:

1. isolate (as root, pid 1 of a fresh pid namespace, in a private mount namespace):
   build a root from nothing, an empty tmpfs into which only the grader's allowlist
   (autograder/allowlist.py: the interpreter, its libraries, rlcourse, the system's
   libraries) is bound read-only, with a fresh /tmp, /dev/shm and /proc, and pivot
   into it. No other path of the machine exists inside; nothing leaks to the host.
2. fork. The parent stays behind as a tiny init: it reaps orphans and, when the worker
   ends, writes how it ended (exit code or signal, CPU time, peak memory) on the status
   pipe. When it exits the kernel kills everything left in the pid namespace.
3. confine the child: resource limits, no_new_privs, the grader's CPU (if it named
   one), a seccomp filter, and an unprivileged uid/gid.
4. preload the assignment's libraries (numpy, rlcourse, torch with one thread), so their
   import time is not charged to the student (a forked worker has them already); cap
   what Python prints; say hello with the facts of the isolation.
5. run the program (the notebook's code cells, in one namespace, each cell's exception
   recorded and skipped), then answer requests until told to stop or the grader is gone.

Requests and replies travel on two dedicated pipes (never stdin/stdout, which belong to
the student's prints), one JSON line each.
"""

import ctypes
import errno
import functools
import importlib
import io
import json
import linecache
import os
import random
import re
import resource
import select
import signal
import socket
import struct
import sys
import time
import traceback
import types

MS_RDONLY, MS_NOSUID, MS_NODEV, MS_NOEXEC = 1, 2, 4, 8
MS_REMOUNT, MS_BIND, MS_REC, MS_PRIVATE = 32, 4096, 16384, 1 << 18
PR_SET_NO_NEW_PRIVS, PR_SET_SECCOMP, SECCOMP_MODE_FILTER, PR_SET_PDEATHSIG = 38, 22, 2, 1
CLONE_NEWNS, CLONE_NEWIPC, CLONE_NEWPID, CLONE_NEWNET = 0x00020000, 0x08000000, 0x20000000, 0x40000000
MESSAGE_CHARS = 500  # how much of an exception's message goes back to the grader
CELL_NAME = re.compile(r"<cell (\d+)>")


def main(argv):
    if argv[1:2] != ["--zygote"]:
        sys.exit("usage: worker_main.py --zygote SETTINGS_JSON (the grader starts it; see autograder/sandbox.py)")
    serve_zygote(json.loads(argv[2]))


def run(config, protocol):
    """Isolate, fork the init, confine the worker and serve (steps 1 to 5 above)."""
    sys.argv = [""]  # the student sees an ordinary, empty command line
    facts = {"namespaces": False}
    if config["isolate"]:
        facts.update(isolate_filesystem(config))
    worker_pid = os.fork()
    if worker_pid:
        supervise(worker_pid, config)
    os.close(config["fds"]["status"])
    if not config["isolate"]:
        # Without a mount namespace the interpreter may lie where the unprivileged uid
        # cannot read (under /root, mode 700): import the trusted libraries while still root.
        preload(config["preload"])
    facts.update(confine(config))
    Server(protocol, config, facts).serve()


def load_protocol(source):
    """protocol.py's source as a module (the worker cannot import the autograder package)."""
    module = types.ModuleType("_sandbox_protocol")
    sys.modules[module.__name__] = module
    exec(compile(source, "protocol.py", "exec"), module.__dict__)
    return module


# ---------------------------------------------------------------- 0. the zygote


def serve_zygote(settings):
    """Import the libraries, then fork a worker for each request on a control socket.

    There is one control socket per grading process that this zygote serves (settings
    "fds"). A request is one message: {"config": ..., "environment": ...} with four file
    descriptors attached (the worker's ends of the request, reply and status pipes, and
    the write end of its output pipe). The answer, on the same socket, is {"pid": ...}
    with a pidfd attached, by which the grader watches and kills the new process. A
    socket that its grading process closes (or leaves behind, by exiting, even killed
    outright) is closed here, and the workers forked for it are killed and their control
    groups removed: no worker outlives the process that asked for it. The zygote ends
    when no socket is left.
    """
    preload(settings["preload"])
    protocol = load_protocol(settings["protocol_source"])  # compiled once, not in every worker
    controls = [socket.socket(fileno=fd) for fd in settings["fds"]]
    workers = {}  # pid -> (its control socket, its control group folders), until reaped
    leftovers = []  # control group folders of killed workers, removed once their processes are gone
    while controls:
        for pid in reap():
            workers.pop(pid, None)
        leftovers = remove_groups(leftovers)
        for control in select.select(controls, [], [], 1.0)[0]:
            try:
                message, fds, _, _ = socket.recv_fds(control, 1 << 22, 4)
            except OSError:
                message, fds = b"", []
            if not message:  # its grading process is gone
                leftovers += end_workers_of(control, workers)
                control.close()
                controls.remove(control)
                continue
            request = json.loads(message)
            zygote = os.getpid()
            pid = os.fork()
            if pid == 0:
                for each in controls:
                    each.close()
                spawned(request, fds, protocol, zygote)
            workers[pid] = (control, request["config"].get("cgroup", []))
            for fd in fds:
                os.close(fd)
            pidfd = os.pidfd_open(pid)  # before the next reap(), so the pid cannot be reused yet
            try:
                socket.send_fds(control, [json.dumps({"pid": pid}).encode()], [pidfd])
            except OSError:
                leftovers += end_workers_of(control, workers)
                control.close()
                controls.remove(control)
            finally:
                os.close(pidfd)
    remove_groups(leftovers, seconds=5)
    os._exit(0)


def end_workers_of(control, workers):
    """SIGKILL the workers forked for `control` (their inits die with them, and with each
    init its pid namespace); returns their control group folders, to remove once empty.
    A pid in `workers` is not reaped yet, so it still names that worker."""
    folders = []
    for pid, (owner, groups) in list(workers.items()):
        if owner is control:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            workers[pid] = (None, groups)
            folders += groups
    return folders


def remove_groups(folders, seconds=0.0):
    """Remove the control group folders whose processes are gone (trying for up to
    `seconds`); returns those still in use. The grader removes its workers' groups itself;
    this is for the workers of a grading process that ended without doing so."""
    deadline = time.monotonic() + seconds
    while True:
        left = []
        for folder in folders:
            try:
                os.rmdir(folder)
            except OSError as error:
                if error.errno == errno.EBUSY:
                    left.append(folder)  # a process of it is still dying
                # else it is gone already (the grader removed it), or cannot be removed at all
        if not left or time.monotonic() >= deadline:
            return left
        reap()
        folders = left
        time.sleep(0.02)


def reap():
    """Collect the zygote's ended children (the grader watches them through pidfds); their pids."""
    pids = []
    while True:
        try:
            pid, _ = os.waitpid(-1, os.WNOHANG)
        except ChildProcessError:
            return pids
        if pid == 0:
            return pids
        pids.append(pid)


def spawned(request, fds, protocol, zygote):
    """A freshly forked process: become the worker's sandbox, then run it. Never returns.

    Before anything else it joins the worker's control groups (made by the grader) and
    asks to be killed when the zygote dies, so no process of the worker is ever outside
    its limits or outlives the zygote.
    """
    try:
        config = request["config"]
        join_groups(config.get("cgroup", []))
        die_with_parent(pid=zygote)
        requests, replies, status, output = fds
        os.setsid()  # out of the grader's session and process group, like start_new_session
        null = os.open(os.devnull, os.O_RDONLY)
        os.dup2(null, 0)
        os.dup2(output, 1)
        os.dup2(output, 2)
        for fd in (null, output):
            os.close(fd)
        os.environ.clear()
        os.environ.update(request["environment"])
        config["fds"] = {"requests": requests, "replies": replies, "status": status}
        if config["isolate"]:
            enter_namespaces(config)
        run(config, protocol)
    except BaseException:
        traceback.print_exc()
    os._exit(70)


def join_groups(folders):
    """Move this process into each control group folder (every process it starts follows)."""
    for folder in folders:
        with open(os.path.join(folder, "cgroup.procs"), "w") as procs:
            procs.write(str(os.getpid()))


def die_with_parent(pid=None, pidfd=None):
    """SIGKILL this process when its parent ends: the parent is `pid`, or the process of
    `pidfd` where the parent lies outside this process's pid namespace. If the parent
    ended before the request took effect, end now."""
    libc().prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    gone = os.getppid() != pid if pidfd is None else bool(select.select([pidfd], [], [], 0)[0])
    if gone:
        os._exit(0)


def enter_namespaces(config):
    """New mount, IPC, network and pid namespaces, as `unshare --fork --kill-child
    --mount-proc` gives them: this process stays outside and waits; its child, pid 1
    inside, gets its own /proc and returns to run the worker."""
    if libc().unshare(CLONE_NEWNS | CLONE_NEWIPC | CLONE_NEWNET | CLONE_NEWPID) != 0:
        code = ctypes.get_errno()
        raise OSError(code, f"unshare: {os.strerror(code)}")
    outside = os.pidfd_open(os.getpid())  # its pid means nothing inside the new namespace
    child = os.fork()
    if child:
        os.close(outside)
        for fd in [*config["fds"].values(), 0, 1, 2]:
            os.close(fd)  # only the namespace's processes hold the grader's pipes
        _, status = os.waitpid(child, 0)
        os._exit(os.waitstatus_to_exitcode(status) & 0xFF)
    die_with_parent(pidfd=outside)  # --kill-child: gone when the outside one is
    os.close(outside)
    mount(None, "/", None, MS_REC | MS_PRIVATE)
    mount("proc", "/proc", "proc", MS_NOSUID | MS_NODEV | MS_NOEXEC)


# ---------------------------------------------------------------- 1. isolate (root)


@functools.cache
def libc():
    library = ctypes.CDLL(None, use_errno=True)
    library.mount.argtypes = [ctypes.c_char_p, ctypes.c_char_p, ctypes.c_char_p, ctypes.c_ulong, ctypes.c_char_p]
    return library


def mount(source, target, fstype, flags, options=None):
    """mount(2), raising OSError with the target named (Python 3.11 has no os.mount)."""
    encoded = [None if text is None else os.fsencode(text) for text in (source, target, fstype, options)]
    if libc().mount(encoded[0], encoded[1], encoded[2], flags, encoded[3]) != 0:
        code = ctypes.get_errno()
        raise OSError(code, f"mount on {target}: {os.strerror(code)}")


NEW_ROOT = "/tmp"  # where the new root is built: a folder every system has; the tmpfs covers it here only
FRESH = ("/tmp", "/dev/shm")  # writable, empty, private to the worker
ROOT_BYTES, SHM_BYTES, MASK_BYTES = 1024 * 1024, 16 * 1024 * 1024, 4096
SYS_PIVOT_ROOT = {"x86_64": 155, "aarch64": 41}
MNT_DETACH = 2


def isolate_filesystem(config):
    """Build the worker's root from nothing and move into it; returns the facts of it.

    config["root"] (autograder/allowlist.py) lists what is bound in. Each path is opened
    before anything is mounted, then bound read-only at its own absolute path into an
    empty tmpfs, with the listed symbolic links, device nodes and a minimal /etc; what
    config["root"]["mask"] names inside a bound folder is covered by an empty read-only
    mount; /tmp and /dev/shm are fresh and writable, /proc is this pid namespace's own.
    Then pivot_root, and the machine's root is detached: no path leads back to it.
    Nothing here leaks to the host: the mount namespace is private.
    """
    mount(None, "/", None, MS_REC | MS_PRIVATE)  # nothing done here propagates to the host
    masked = build_root(config["root"], config["folder_bytes"])
    readonly, failures = make_readonly(NEW_ROOT, skip=[NEW_ROOT + path for path in (*FRESH, "/proc")])
    enter_root(NEW_ROOT)
    os.makedirs(config["workdir"], mode=0o700)
    if config["uid"] is not None:
        os.chown(config["workdir"], config["uid"], config["gid"])
    return {"namespaces": True, **root_facts(config, masked), "fresh": [*FRESH, "/proc"],
            "readonly_mounts": readonly, "readonly_failures": failures}


def build_root(root, folder_bytes):
    """Build the new root at NEW_ROOT, still writable; returns the paths it covered (masked)."""
    handles = {path: os.open(path, os.O_PATH) for path in [*root["bind"], *root["devices"]]
               if os.path.lexists(path)}  # before NEW_ROOT's tmpfs covers what lies below it
    mount("tmpfs", NEW_ROOT, "tmpfs", MS_NOSUID | MS_NODEV, f"mode=0755,size={ROOT_BYTES}")
    for path, handle in handles.items():
        bind(handle, NEW_ROOT + path)
        os.close(handle)
    for link, target in root["links"]:
        os.makedirs(os.path.dirname(NEW_ROOT + link), mode=0o755, exist_ok=True)
        os.symlink(target, NEW_ROOT + link)
    for path, text in root["files"].items():
        os.makedirs(os.path.dirname(NEW_ROOT + path), mode=0o755, exist_ok=True)
        with open(NEW_ROOT + path, "w") as file:
            file.write(text)
    masked = [path for path in root["mask"] if mask(NEW_ROOT + path)]
    fresh("/tmp", folder_bytes)
    fresh("/dev/shm", SHM_BYTES)
    os.makedirs(NEW_ROOT + "/proc", mode=0o555)
    mount("proc", NEW_ROOT + "/proc", "proc", MS_NOSUID | MS_NODEV | MS_NOEXEC)
    return masked


def root_facts(config, masked):
    """What the worker reports of its root, looked at after the pivot: what is bound in,
    and which protected paths show nothing of theirs (absent, covered, or only the way
    to a bound path: those are "kept"); any other is "visible"."""
    root = config["root"]
    bound = [path for path in root["bind"] if os.path.lexists(path)]
    hidden = [path for path in config["hide"] if not os.path.lexists(path) or path in masked
              or any(kept != path and inside(kept, path) for kept in bound)]
    return {"bound": bound, "devices": [os.path.basename(path) for path in root["devices"] if os.path.exists(path)],
            "masked": masked, "hidden": hidden,
            "kept": [kept for kept in bound if any(inside(kept, path) for path in hidden)],
            "visible": [path for path in config["hide"] if path not in hidden]}


def bind(handle, target):
    """Bind what `handle` (an O_PATH descriptor) names at `target`, with the mounts below it."""
    source = f"/proc/self/fd/{handle}"
    if os.path.isdir(source):
        os.makedirs(target, mode=0o755, exist_ok=True)
    else:
        os.makedirs(os.path.dirname(target), mode=0o755, exist_ok=True)
        os.close(os.open(target, os.O_CREAT | os.O_WRONLY, 0o000))
    mount(source, target, None, MS_BIND | MS_REC)


def mask(target):
    """Cover `target` (a folder with an empty tmpfs, a file with an empty file), read-only
    from the start; False if there is nothing there."""
    if not os.path.lexists(target):
        return False
    if os.path.isdir(target) and not os.path.islink(target):
        mount("tmpfs", target, "tmpfs", MS_NOSUID | MS_NODEV | MS_RDONLY, f"mode=0755,size={MASK_BYTES}")
    else:
        empty = NEW_ROOT + "/.empty"  # in the root tmpfs, named only until it is bound
        os.close(os.open(empty, os.O_CREAT | os.O_WRONLY, 0o000))
        mount(empty, target, None, MS_BIND)
        os.unlink(empty)
    return True


def fresh(path, size):
    """A writable, empty tmpfs at `path` of the new root, for everyone (sticky, as /tmp is)."""
    os.makedirs(NEW_ROOT + path, mode=0o755, exist_ok=True)
    mount("tmpfs", NEW_ROOT + path, "tmpfs", MS_NOSUID | MS_NODEV, f"mode=1777,size={size}")


def enter_root(new_root):
    """Make `new_root` the root of this mount namespace and detach the old one.

    pivot_root(".", ".") stacks the old root on top of the new one; unmounting it from
    a descriptor of the old root leaves the new root alone. Every process whose root
    was the old one (the waiting process outside the pid namespace, too) moves with it.
    """
    old = os.open("/", os.O_DIRECTORY | os.O_RDONLY)
    try:
        os.chdir(new_root)
        if libc().syscall(SYS_PIVOT_ROOT[os.uname().machine], b".", b".") != 0:
            raise OSError(ctypes.get_errno(), f"pivot_root: {os.strerror(ctypes.get_errno())}")
        os.fchdir(old)
        if libc().umount2(b".", MNT_DETACH) != 0:
            raise OSError(ctypes.get_errno(), f"umount2 of the old root: {os.strerror(ctypes.get_errno())}")
    finally:
        os.close(old)
    os.chdir("/")


def inside(path, folder):
    """Whether `path` is `folder` or lies below it (both absolute and normalised)."""
    return path == folder or path.startswith(folder.rstrip("/") + "/")


def make_readonly(under, skip):
    """Remount every mount at or below `under` read-only except those at or below `skip`;
    returns (count, failures). Per-mount nosuid/nodev/noexec are kept."""
    count, failures = 0, []
    for mount_point, options in mounts():
        if not inside(mount_point, under) or any(inside(mount_point, path) for path in skip):
            continue
        if "ro" in options:  # mounted read-only already (a mask, say)
            count += 1
            continue
        flags = MS_REMOUNT | MS_BIND | MS_RDONLY
        flags |= sum(flag for name, flag in (("nosuid", MS_NOSUID), ("nodev", MS_NODEV), ("noexec", MS_NOEXEC))
                     if name in options)
        try:
            mount(None, mount_point, None, flags)
            count += 1
        except OSError as error:
            failures.append(f"{mount_point[len(under):] or '/'}: {error.strerror}")
    return count, failures


def mounts():
    """(mount point, per-mount options) for each line of /proc/self/mountinfo."""
    with open("/proc/self/mountinfo") as table:
        for line in table:
            fields = line.split()
            point = re.sub(r"\\([0-7]{3})", lambda match: chr(int(match.group(1), 8)), fields[4])
            yield point, set(fields[5].split(","))


# ---------------------------------------------------------------- 2. supervise (init)


def supervise(worker_pid, config):
    """Stay behind as init: reap every process, report how the worker ended, then exit.

    The worker is not pid 1, so signals reach it as usual (a pid-1 process ignores
    SIGXCPU, for one). Exiting here makes the kernel kill whatever the student left.
    """
    os.close(config["fds"]["requests"])
    os.close(config["fds"]["replies"])
    while True:
        try:
            pid, status, usage = os.wait4(-1, 0)
        except ChildProcessError:
            os._exit(0)
        if pid == worker_pid:
            break
    report = {"cpu_seconds": usage.ru_utime + usage.ru_stime, "max_rss_bytes": usage.ru_maxrss * 1024}
    if os.WIFSIGNALED(status):
        report["signal"] = os.WTERMSIG(status)
    else:
        report["exit_code"] = os.waitstatus_to_exitcode(status)
    try:
        os.write(config["fds"]["status"], json.dumps(report).encode() + b"\n")
    finally:
        os._exit(0)


# ---------------------------------------------------------------- 3. confine


def confine(config):
    """Resource limits, no_new_privs, the CPU, the seccomp filter, the unprivileged uid and
    the working folder.

    The limits come first, while we may still lower the hard limits and before the uid
    changes; the uid changes last, since afterwards nothing can be raised again. The
    limits of the worker as a whole (memory, processes, the cpuset) are its control
    groups', joined by `spawned`; RLIMIT_AS stays per process, so that one allocation
    too large for the worker fails with a MemoryError the student can read rather than
    a kill.
    """
    limits = config["limits"]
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
    return {"uid": os.getuid(), "gid": os.getgid(), "groups": os.getgroups(), "no_new_privs": no_new_privs(),
            "capabilities": effective_capabilities(), "seccomp": seccomp, "cpu": pinned,
            "limits": {name: resource.getrlimit(getattr(resource, name))[0]
                       for name in ("RLIMIT_AS", "RLIMIT_CPU", "RLIMIT_FSIZE", "RLIMIT_NPROC", "RLIMIT_NOFILE")}}


# The audit architecture seccomp reports, and the numbers of the syscalls the filter looks at.
AUDIT_ARCH = {"x86_64": 0xC000003E, "aarch64": 0xC00000B7}
SYSCALLS = {
    0xC000003E: {"clone": 56, "unshare": 272, "setns": 308, "clone3": 435, "add_key": 248, "request_key": 249,
                 "keyctl": 250, "sched_setaffinity": 203, "setsid": 112},
    0xC00000B7: {"clone": 220, "unshare": 97, "setns": 268, "clone3": 435, "add_key": 217, "request_key": 218,
                 "keyctl": 219, "sched_setaffinity": 122, "setsid": 157},
}
CLONE_NEW_FLAGS = 0x7E020000  # CLONE_NEWNS, NEWCGROUP, NEWUTS, NEWIPC, NEWUSER, NEWPID, NEWNET
EPERM, ENOSYS = 1, 38
# What the student's processes may never call, and the error they get instead:
DENIED = (
    ("unshare", EPERM), ("setns", EPERM),  # namespaces of their own (clone's flags are checked apart)
    ("clone3", ENOSYS),  # its flags lie in memory a filter cannot read; glibc then falls back to clone
    # The uid's kernel keyring outlives the worker, and uids are reused: a note left there
    # would reach a later student.
    ("add_key", EPERM), ("request_key", EPERM), ("keyctl", EPERM),
    # The worker stays on the CPU the grader gave it, in the session (and so the scheduler
    # autogroup) it was started in: it cannot take CPU time from another grading process.
    ("sched_setaffinity", EPERM), ("setsid", EPERM),
)
SECCOMP_SUMMARY = "no new namespaces, no keyring, no sched_setaffinity, no setsid"


def seccomp_program(arch):
    """The filter as classic BPF instructions (opcode, jump if true, jump if false, constant);
    a jump skips that many instructions. Syscalls of another ABI (i386, x32), which use
    other numbers, are refused."""
    numbers = SYSCALLS[arch]
    load, jeq, jge, jset, ret = 0x20, 0x15, 0x35, 0x45, 0x06
    allow, deny = 0x7FFF0000, 0x00050000  # SECCOMP_RET_ALLOW, SECCOMP_RET_ERRNO | errno
    program = [
        (load, 0, 0, 4),  # the architecture
        (jeq, 1, 0, arch), (ret, 0, 0, deny | ENOSYS),
        (load, 0, 0, 0),  # the syscall number
        (jge, 0, 1, 0x40000000), (ret, 0, 0, deny | ENOSYS),  # x32 numbers
    ]
    for name, error in DENIED:
        program += [(jeq, 0, 1, numbers[name]), (ret, 0, 0, deny | error)]
    program += [
        (jeq, 0, 3, numbers["clone"]), (load, 0, 0, 16),  # clone's flags: the low half of its first argument
        (jset, 0, 1, CLONE_NEW_FLAGS), (ret, 0, 0, deny | EPERM),
        (ret, 0, 0, allow),
    ]
    return program


def install_seccomp():
    """A seccomp filter that refuses the student's processes the syscalls of DENIED, and
    clone with a CLONE_NEW* flag.

    Namespaces: an unprivileged user namespace would give the student's code capabilities
    inside it, and with them the kernel's less-travelled code (netfilter, mounts), a
    common way out of sandboxes. The masks would hold (inherited mounts are locked), but
    the surface is not worth having. The keyring, the CPU and the session: see DENIED.
    Returns what was installed (SECCOMP_SUMMARY), or None on an architecture the table
    does not know.
    """
    arch = AUDIT_ARCH.get(os.uname().machine)
    if arch not in SYSCALLS:
        return None
    program = seccomp_program(arch)
    code = b"".join(struct.pack("HBBI", *instruction) for instruction in program)
    filters = ctypes.create_string_buffer(code, len(code))

    class Program(ctypes.Structure):
        _fields_ = [("len", ctypes.c_ushort), ("filter", ctypes.c_void_p)]

    fprog = Program(len(program), ctypes.addressof(filters))
    if libc().prctl(PR_SET_SECCOMP, SECCOMP_MODE_FILTER, ctypes.byref(fprog), 0, 0) != 0:
        raise OSError(ctypes.get_errno(), "prctl(PR_SET_SECCOMP)")
    return SECCOMP_SUMMARY


def no_new_privs():
    return status_field("NoNewPrivs") == "1"


def effective_capabilities():
    """The effective capability mask (0 once root's uid is gone), or None if unknown."""
    value = status_field("CapEff")
    return int(value, 16) if value else None


def status_field(name):
    with open("/proc/self/status") as status:
        for line in status:
            key, _, value = line.partition(":")
            if key == name:
                return value.strip()
    return None


# ---------------------------------------------------------------- 4. capped output


class OutputBudget:
    """What Python code may still print: one budget for stdout and stderr together.

    Past the budget a write costs only a length count, so printing 50 MB on one line
    neither fills the pipe nor slows the grader. The count is reported as `cut`.
    """

    def __init__(self, limit):
        self.left = limit
        self.cut = 0

    def write(self, fd, data, length):
        if self.left <= 0:
            self.cut += length
            return
        piece = data[: self.left]
        self.cut += length - len(piece)
        raw = piece.encode("utf-8", "replace") if isinstance(piece, str) else bytes(piece)
        self.left -= len(raw)
        while raw:
            try:
                raw = raw[os.write(fd, raw):]
            except OSError:
                return


class CappedBytes(io.RawIOBase):
    """sys.stdout.buffer: bytes written through the shared budget."""

    def __init__(self, fd, budget):
        self._fd, self._budget = fd, budget

    def writable(self):
        return True

    def write(self, data):
        data = memoryview(data).cast("B")
        self._budget.write(self._fd, data, len(data))
        return len(data)

    def fileno(self):
        return self._fd


class CappedText(io.TextIOBase):
    """sys.stdout and sys.stderr: unbuffered text written through the shared budget."""

    def __init__(self, fd, budget, name):
        self._fd, self._budget, self._name = fd, budget, name
        self.buffer = CappedBytes(fd, budget)

    encoding = "utf-8"
    errors = "replace"

    @property
    def name(self):
        return self._name

    def writable(self):
        return True

    def write(self, text):
        if not isinstance(text, str):
            raise TypeError(f"write() argument must be str, not {type(text).__name__}")
        self._budget.write(self._fd, text, len(text))
        return len(text)

    def fileno(self):
        return self._fd

    def isatty(self):
        return False


# ---------------------------------------------------------------- 5. serve


class Failure(Exception):
    """A request that could not be answered; `details` is the error part of the reply.

    kind: "student" (the student's code raised), "missing" (no such class, function or
    attribute), "unencodable" (the result has no plain-data form or is too large),
    "bad_request" (the grader asked for something malformed), "file" (a submission file
    could not be written), "internal" (the worker's
    own code failed, perhaps because the student's code broke something it relies on).
    """

    def __init__(self, kind, message, error=None, **details):
        super().__init__(message)
        self.error = error  # the student's exception, kept here (never sent)
        self.details = {"kind": kind, "message": message, **details}


class Server:
    """The worker's state: the student's namespace, the objects built for the grader, the pipes."""

    def __init__(self, protocol, config, facts):
        self.protocol = protocol
        self.config = config
        self.facts = facts
        self.requests = os.fdopen(config["fds"]["requests"], "rb", buffering=1 << 16)
        self.reply_fd = config["fds"]["replies"]
        self.main_pid = os.getpid()
        self.cells = None
        self.objects = {}
        self.next_handle = 1
        # The student's code runs in a module of its own that stands as __main__ (as in
        # Jupyter), so dataclasses and `if __name__ == "__main__"` behave as expected.
        self.worker_module = sys.modules["__main__"]
        module = types.ModuleType("__main__")
        sys.modules["__main__"] = module
        self.namespace = module.__dict__
        self.budget = OutputBudget(config["limits"]["output_bytes"])
        self.operations = {
            "file": self.op_file, "program": self.op_program, "new": self.op_new, "call": self.op_call,
            "get": self.op_get, "set": self.op_set, "function": self.op_function, "exists": self.op_exists,
            "seed": self.op_seed, "batch": self.op_batch,
        }

    def serve(self):
        """Preload, cap the output, say hello, then answer one request per line until "stop" or EOF."""
        try:
            started = time.perf_counter()
            preload(self.config["preload"])
            self.facts["import_seconds"] = time.perf_counter() - started
        except BaseException as error:
            self.send({"hello": {"problem": f"could not import: {type(error).__name__}: {error}"[:MESSAGE_CHARS]}})
            os._exit(1)
        sys.stdout = CappedText(1, self.budget, "<stdout>")
        sys.stderr = CappedText(2, self.budget, "<stderr>")
        self.send({"hello": self.facts})
        limit = self.protocol.MAX_MESSAGE_BYTES
        while True:
            line = self.requests.readline(limit + 1)
            if not line:
                os._exit(0)  # the grader is gone
            if not line.endswith(b"\n"):
                self.skip_rest_of_line()
                self.send({"id": None, "error": {"kind": "bad_request", "message": "request too long"}})
                continue
            reply, stop = self.answer(line)
            self.send(reply)
            if stop:
                os._exit(0)

    def skip_rest_of_line(self):
        while True:
            chunk = self.requests.readline(1 << 20)
            if not chunk or chunk.endswith(b"\n"):
                return

    def answer(self, line):
        """(reply, stop) for one request line; the reply is {"id", "ok": value} or {"id", "error": details}."""
        try:
            request = self.protocol.loads(line)
        except self.protocol.ProtocolError as error:
            return {"id": None, "error": {"kind": "bad_request", "message": str(error)}}, False
        request_id = request.get("id") if isinstance(request, dict) else None
        stop = isinstance(request, dict) and request.get("op") == "stop"
        reply = {"id": request_id}
        try:
            reply["ok"] = None if stop else self.perform(request)
        except Failure as failure:
            reply["error"] = failure.details
        except Exception as error:  # the worker's own code failed, perhaps because the student broke it
            message = f"{type(error).__name__}: {safe_str(error)}"[:MESSAGE_CHARS]
            reply["error"] = {"kind": "internal", "message": message}
        if self.budget.cut:
            reply["cut"] = self.budget.cut  # what Python-level prints dropped, for the output note
        return reply, stop

    def send(self, message):
        """Write one reply line; a result that cannot be encoded becomes an "unencodable" error."""
        self.fork_guard()
        try:
            line = self.protocol.dumps(message)
        except BaseException as error:  # a student's __repr__ or list subclass may raise anything
            kind = self.protocol.ProtocolError
            text = str(error) if isinstance(error, kind) else f"{type(error).__name__}: {safe_str(error)}"
            fallback = {"id": message.get("id"), "error": {"kind": "unencodable", "message": text[:MESSAGE_CHARS]}}
            line = self.protocol.dumps(fallback)
        view = memoryview(line)
        while view:
            view = view[os.write(self.reply_fd, view):]

    def fork_guard(self):
        """A process the student forked must never run the worker's own code: end it here."""
        if os.getpid() != self.main_pid:
            os._exit(0)

    # -------------------------------------------------------- running student code

    def run_student(self, function, *args, **kwargs):
        """Call student code; any exception it raises becomes a "student" Failure with its location."""
        try:
            return function(*args, **kwargs)
        except BaseException as error:
            raise Failure("student", error=error, **self.describe(error)) from None
        finally:
            self.fork_guard()

    def describe(self, error):
        """Type, short message and place (cell, line, source) of an exception from student code."""
        message = safe_str(error)
        cell, line = self.location(error)
        details = {"type": type(error).__name__, "message": message[:MESSAGE_CHARS], "cell": cell, "line": line,
                   "code": self.source_line(cell, line),
                   "memory": isinstance(error, MemoryError) or "allocate memory" in message
                   or "not enough memory" in message}
        return details

    def location(self, error):
        """(cell index, line) of the innermost frame in a student cell, or (None, None)."""
        cell = line = None
        if isinstance(error, SyntaxError) and CELL_NAME.fullmatch(str(error.filename)):
            return int(CELL_NAME.fullmatch(error.filename).group(1)), error.lineno
        for frame, lineno in traceback.walk_tb(error.__traceback__):
            match = CELL_NAME.fullmatch(frame.f_code.co_filename)
            if match:
                cell, line = int(match.group(1)), lineno
        return cell, line

    def source_line(self, cell, line):
        if cell is None or line is None or not self.cells or cell >= len(self.cells):
            return None
        lines = self.cells[cell].splitlines()
        return lines[line - 1].strip()[:200] if 0 < line <= len(lines) else None

    def perform(self, request):
        if not isinstance(request, dict) or request.get("op") not in self.operations:
            raise Failure("bad_request", f"unknown request {safe_str(request)[:80]}")
        return self.operations[request["op"]](request)

    # -------------------------------------------------------- the operations

    def op_file(self, request):
        """Write (or append to) one of the submission's files in the working folder, before the program."""
        if self.cells is not None:
            raise Failure("bad_request", "files come before the program")
        name, data = request.get("name"), request.get("data")
        parts = name.split("/") if isinstance(name, str) else []
        if not parts or name.startswith("/") or any(part in ("", ".", "..") for part in parts):
            raise Failure("bad_request", f"bad file name {safe_str(name)[:80]}")
        if not isinstance(data, bytes):
            raise Failure("bad_request", f"the content of {name} must be bytes")
        try:
            if len(parts) > 1:
                os.makedirs(os.path.dirname(name), exist_ok=True)
            with open(name, "ab" if request.get("append") else "wb") as file:
                file.write(data)
        except OSError as error:  # too large for RLIMIT_FSIZE, or the folder is full
            raise Failure("file", f"{name}: {error.strerror}") from None
        return None

    def op_program(self, request):
        """Run each code cell in the one namespace, recording and skipping the ones that raise."""
        if self.cells is not None:
            raise Failure("bad_request", "the program has already run")
        cells = request.get("cells")
        if not isinstance(cells, list) or not all(isinstance(cell, str) for cell in cells):
            raise Failure("bad_request", "cells must be a list of strings")
        self.cells = cells
        sys.path.insert(0, os.getcwd())  # as in Jupyter: the submission's own modules import
        seed_everything(self.config["seed"])
        started = time.perf_counter()
        errors = []
        for index, source in enumerate(cells):
            name = f"<cell {index}>"
            linecache.cache[name] = (len(source), None, source.splitlines(True), name)
            try:
                code = compile(source, name, "exec")
            except SyntaxError as error:
                errors.append(self.cell_error(index, self.describe(error)))
                continue
            try:
                self.run_student(exec, code, self.namespace)
            except Failure as failure:
                errors.append(self.cell_error(index, failure.details))
        return {"cell_errors": errors, "seconds": time.perf_counter() - started}

    @staticmethod
    def cell_error(index, details):
        where = f" (line {details['line']})" if details.get("line") else ""
        return (index, details["type"], details["message"] + where)

    def op_new(self, request):
        cls = self.global_name(request, "class")
        if not isinstance(cls, type):
            raise Failure("missing", f"{request['class']} is not a class")
        return self.store(self.run_student(cls, *self.arguments(request), **self.keywords(request)))

    def op_call(self, request):
        target = self.object(request)
        method = self.attribute(target, self.text(request, "method"))
        if not callable(method):
            raise Failure("missing", f"{request['method']} is not a method")
        result = self.run_student(method, *self.arguments(request), **self.keywords(request))
        return self.store(result) if request.get("keep") else result

    def op_get(self, request):
        value = self.attribute(self.object(request), self.text(request, "attribute"))
        return self.store(value) if request.get("keep") else value

    def op_set(self, request):
        """Set an attribute; a torch tensor or parameter is overwritten in place, under no_grad."""
        path = self.text(request, "attribute")
        parent_path, _, name = path.rpartition(".")
        parent = self.attribute(self.object(request), parent_path) if parent_path else self.object(request)
        value = request.get("value")
        torch = sys.modules.get("torch")
        current = self.run_student(getattr, parent, name, None)
        if torch is not None and isinstance(current, torch.Tensor):
            self.run_student(copy_into_tensor, torch, current, value, path)
        else:
            self.run_student(setattr, parent, name, value)
        return None

    def op_function(self, request):
        function = self.global_name(request, "name")
        if not callable(function):
            raise Failure("missing", f"{request['name']} is not a function")
        result = self.run_student(function, *self.arguments(request), **self.keywords(request))
        return self.store(result) if request.get("keep") else result

    def op_exists(self, request):
        name = self.text(request, "name")
        if name not in self.namespace:
            return None
        value = self.namespace[name]
        return "class" if isinstance(value, type) else "function" if callable(value) else "other"

    def op_seed(self, request):
        seed = request.get("seed")
        if not isinstance(seed, int) or isinstance(seed, bool):
            raise Failure("bad_request", "seed must be an int")
        seed_everything(seed)
        return None

    def op_batch(self, request):
        """Several requests in one round trip; the first failure stops it and says where."""
        requests = request.get("ops")
        if not isinstance(requests, list):
            raise Failure("bad_request", "ops must be a list")
        results = []
        for index, inner in enumerate(requests):
            if not isinstance(inner, dict) or inner.get("op") in ("batch", "stop", "program", "file"):
                raise Failure("bad_request", f"request {index} of the batch is not allowed in a batch", index=index)
            try:
                results.append(self.perform(inner))
            except Failure as failure:
                failure.details.update(index=index, results=results)
                raise
        return results

    # -------------------------------------------------------- request fields

    def text(self, request, field):
        value = request.get(field)
        if not isinstance(value, str) or not value:
            raise Failure("bad_request", f"{field} must be a non-empty string")
        return value

    def arguments(self, request):
        args = request.get("args", [])
        if not isinstance(args, (list, tuple)):
            raise Failure("bad_request", "args must be a list")
        return args

    def keywords(self, request):
        kwargs = request.get("kwargs", {})
        if not isinstance(kwargs, dict) or not all(isinstance(key, str) for key in kwargs):
            raise Failure("bad_request", "kwargs must be a dict with string keys")
        return kwargs

    def global_name(self, request, field):
        name = self.text(request, field)
        if name not in self.namespace:
            raise Failure("missing", f"{name} is not defined")
        return self.namespace[name]

    def object(self, request):
        handle = request.get("handle")
        if handle not in self.objects or isinstance(handle, bool):
            raise Failure("bad_request", f"no object has handle {safe_str(handle)[:40]}")
        return self.objects[handle]

    def store(self, value):
        handle = self.next_handle
        self.next_handle += 1
        self.objects[handle] = value
        return handle

    def attribute(self, target, dotted):
        """Follow a dotted attribute path; an attribute that is not there is "missing".

        An AttributeError raised *inside* student code (a property with a bug) is the
        student's error, not a missing attribute: its traceback passes through a cell.
        """
        value = target
        for depth, name in enumerate(dotted.split(".")):
            try:
                value = self.run_student(getattr, value, name)
            except Failure as failure:
                error = failure.error
                if isinstance(error, AttributeError) and failure.details.get("cell") is None:
                    where = ".".join(dotted.split(".")[: depth + 1])
                    raise Failure("missing", f"{type(target).__name__} has no attribute {where}") from None
                raise
        return value


def copy_into_tensor(torch, tensor, value, path):
    """Overwrite `tensor` in place with `value` (same shape, no broadcasting), outside autograd."""
    with torch.no_grad():
        new = torch.as_tensor(value, dtype=tensor.dtype)
        if tuple(new.shape) != tuple(tensor.shape):
            raise ValueError(f"{path} has shape {tuple(tensor.shape)}, the value has shape {tuple(new.shape)}")
        tensor.copy_(new)


def preload(names):
    """Import the heavy libraries before the student's code, torch with a single thread."""
    for name in names:
        importlib.import_module(name)
    if "numpy" in sys.modules:
        importlib.import_module("numpy.random")  # numpy loads it lazily; seeding needs it
    torch = sys.modules.get("torch")
    if torch is not None:
        torch.set_num_threads(1)


def pin_to_cpu(cpu):
    """Run on `cpu` from now on (the grader's thread runs there too, so a request and
    its reply never wait for another CPU to wake up); returns the CPU, or None."""
    if cpu is None or cpu not in os.sched_getaffinity(0):
        return None
    os.sched_setaffinity(0, {cpu})
    return cpu


def seed_everything(seed):
    random.seed(seed)
    if "numpy" in sys.modules:
        sys.modules["numpy"].random.seed(seed)
    if "torch" in sys.modules:
        sys.modules["torch"].manual_seed(seed)


def safe_str(value):
    """str(value), which runs the student's __str__: never let it raise or run long."""
    try:
        text = str(value)
        return text if isinstance(text, str) else "<unprintable>"
    except BaseException:
        return "<unprintable>"


if __name__ == "__main__":
    try:
        main(sys.argv)
    except BaseException:
        traceback.print_exc()
        os._exit(70)
