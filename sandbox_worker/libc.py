"""The C library, and the calls Python 3.11 lacks (mount, unshare, pivot_root, umount2) raising OSError."""

import ctypes
import functools
import os

MS_RDONLY, MS_NOSUID, MS_NODEV, MS_NOEXEC = 1, 2, 4, 8
MS_REMOUNT, MS_BIND, MS_REC, MS_PRIVATE = 32, 4096, 16384, 1 << 18
MNT_DETACH = 2
PR_SET_PDEATHSIG, PR_SET_SECCOMP, PR_SET_NO_NEW_PRIVS = 1, 22, 38
SYS_PIVOT_ROOT = {"x86_64": 155, "aarch64": 41}


@functools.cache
def libc():
    """The process's C library, with errno kept for `check`."""
    library = ctypes.CDLL(None, use_errno=True)
    library.mount.argtypes = [ctypes.c_char_p, ctypes.c_char_p, ctypes.c_char_p, ctypes.c_ulong, ctypes.c_char_p]
    return library


def check(result: int, what: str) -> None:
    """Raise OSError (errno and `what`) when a C call returned non-zero."""
    if result != 0:
        code = ctypes.get_errno()
        raise OSError(code, f"{what}: {os.strerror(code)}")


def mount(source, target, fstype, flags, options=None) -> None:
    """mount(2), raising OSError with the target named."""
    encoded = [None if text is None else os.fsencode(text) for text in (source, target, fstype, options)]
    check(libc().mount(encoded[0], encoded[1], encoded[2], flags, encoded[3]), f"mount on {target}")


def unshare(flags: int) -> None:
    """unshare(2): move this process into new namespaces of the kinds in `flags`."""
    check(libc().unshare(flags), "unshare")


def pivot_root(new_root: bytes, put_old: bytes) -> None:
    """pivot_root(2) through syscall(2), which glibc does not wrap."""
    check(libc().syscall(SYS_PIVOT_ROOT[os.uname().machine], new_root, put_old), "pivot_root")


def detach(target: bytes) -> None:
    """umount2(target, MNT_DETACH): lazily unmount what is mounted at `target`."""
    check(libc().umount2(target, MNT_DETACH), "umount2 of the old root")
