"""Whether this machine can give a worker namespaces of its own (checked once, in a throwaway process)."""

from __future__ import annotations

import functools
import os
import subprocess
import sys

# What the zygote's fork does (worker_main.enter_namespaces), tried once in a throwaway process.
NAMESPACE_PROBE = """
import ctypes, os, sys
flags = 0x00020000 | 0x08000000 | 0x20000000 | 0x40000000  # CLONE_NEWNS, NEWIPC, NEWPID, NEWNET
libc = ctypes.CDLL(None, use_errno=True)
if libc.unshare(flags) != 0:
    sys.exit(f"unshare: {os.strerror(ctypes.get_errno())}")
"""


@functools.cache
def namespace_problem() -> str | None:
    """Why the worker cannot have namespaces here, or None when it can (checked once per process)."""
    if os.geteuid() != 0:
        return "the grader is not running as root"
    probe = subprocess.run([sys.executable, "-I", "-c", NAMESPACE_PROBE], capture_output=True, text=True, timeout=30)
    if probe.returncode != 0:
        return f"new namespaces are refused here ({probe.stderr.strip()[-200:]})"
    return None
