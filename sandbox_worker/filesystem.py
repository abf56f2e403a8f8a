"""The worker's root from nothing: an empty tmpfs, the allowlist bound in read-only, pivot_root into it."""

import os
import re

from .libc import (
    MS_BIND,
    MS_NODEV,
    MS_NOEXEC,
    MS_NOSUID,
    MS_PRIVATE,
    MS_RDONLY,
    MS_REC,
    MS_REMOUNT,
    detach,
    mount,
    pivot_root,
)

NEW_ROOT = "/tmp"  # where the new root is built: a folder every system has; the tmpfs covers it here only
FRESH = ("/tmp", "/dev/shm")  # writable, empty, private to the worker
ROOT_BYTES, SHM_BYTES, MASK_BYTES = 1024 * 1024, 16 * 1024 * 1024, 4096


def isolate_filesystem(config):
    """Build the worker's root from nothing and move into it; returns the facts of it.

    config["root"] (the grader's allowlist) lists what is bound in. Each path is opened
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
    return {
        "namespaces": True,
        **root_facts(config, masked),
        "fresh": [*FRESH, "/proc"],
        "readonly_mounts": readonly,
        "readonly_failures": failures,
    }


def build_root(root, folder_bytes):
    """Build the new root at NEW_ROOT, still writable; returns the paths it covered (masked)."""
    handles = {
        path: os.open(path, os.O_PATH) for path in [*root["bind"], *root["devices"]] if os.path.lexists(path)
    }  # before NEW_ROOT's tmpfs covers what lies below it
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
    hidden = [
        path
        for path in config["hide"]
        if not os.path.lexists(path) or path in masked or any(kept != path and inside(kept, path) for kept in bound)
    ]
    return {
        "bound": bound,
        "devices": [os.path.basename(path) for path in root["devices"] if os.path.exists(path)],
        "masked": masked,
        "hidden": hidden,
        "kept": [kept for kept in bound if any(inside(kept, path) for path in hidden)],
        "visible": [path for path in config["hide"] if path not in hidden],
    }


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
        pivot_root(b".", b".")
        os.fchdir(old)
        detach(b".")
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
        flags |= sum(
            flag
            for name, flag in (("nosuid", MS_NOSUID), ("nodev", MS_NODEV), ("noexec", MS_NOEXEC))
            if name in options
        )
        try:
            mount(None, mount_point, None, flags)
            count += 1
        except OSError as error:
            failures.append(f"{mount_point[len(under) :] or '/'}: {error.strerror}")
    return count, failures


def mounts():
    """(mount point, per-mount options) for each line of /proc/self/mountinfo."""
    with open("/proc/self/mountinfo") as table:
        for line in table:
            fields = line.split()
            point = re.sub(r"\\([0-7]{3})", lambda match: chr(int(match.group(1), 8)), fields[4])
            yield point, set(fields[5].split(","))
