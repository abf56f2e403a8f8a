"""The worker's seccomp filter: no new namespaces, no keyring, no CPU or session changes."""

import ctypes
import os
import struct

from .libc import PR_SET_SECCOMP, libc

SECCOMP_MODE_FILTER = 2

# The audit architecture seccomp reports, and the numbers of the syscalls the filter looks at.
AUDIT_ARCH = {"x86_64": 0xC000003E, "aarch64": 0xC00000B7}
SYSCALLS = {
    0xC000003E: {
        "clone": 56,
        "unshare": 272,
        "setns": 308,
        "clone3": 435,
        "add_key": 248,
        "request_key": 249,
        "keyctl": 250,
        "sched_setaffinity": 203,
        "setsid": 112,
    },
    0xC00000B7: {
        "clone": 220,
        "unshare": 97,
        "setns": 268,
        "clone3": 435,
        "add_key": 217,
        "request_key": 218,
        "keyctl": 219,
        "sched_setaffinity": 122,
        "setsid": 157,
    },
}
CLONE_NEW_FLAGS = 0x7E020000  # CLONE_NEWNS, NEWCGROUP, NEWUTS, NEWIPC, NEWUSER, NEWPID, NEWNET
EPERM, ENOSYS = 1, 38
# What the student's processes may never call, and the error they get instead:
DENIED = (
    ("unshare", EPERM),
    ("setns", EPERM),  # namespaces of their own (clone's flags are checked apart)
    ("clone3", ENOSYS),  # its flags lie in memory a filter cannot read; glibc then falls back to clone
    # The uid's kernel keyring outlives the worker, and uids are reused: a note left there
    # would reach a later student.
    ("add_key", EPERM),
    ("request_key", EPERM),
    ("keyctl", EPERM),
    # The worker stays on the CPU the grader gave it, in the session (and so the scheduler
    # autogroup) it was started in: it cannot take CPU time from another grading process.
    ("sched_setaffinity", EPERM),
    ("setsid", EPERM),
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
        (jeq, 1, 0, arch),
        (ret, 0, 0, deny | ENOSYS),
        (load, 0, 0, 0),  # the syscall number
        (jge, 0, 1, 0x40000000),
        (ret, 0, 0, deny | ENOSYS),  # x32 numbers
    ]
    for name, error in DENIED:
        program += [(jeq, 0, 1, numbers[name]), (ret, 0, 0, deny | error)]
    program += [
        (jeq, 0, 3, numbers["clone"]),
        (load, 0, 0, 16),  # clone's flags: the low half of its first argument
        (jset, 0, 1, CLONE_NEW_FLAGS),
        (ret, 0, 0, deny | EPERM),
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
