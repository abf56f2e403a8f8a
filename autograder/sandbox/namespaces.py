"""Whether this machine can give a worker namespaces of its own (checked once, in a throwaway process)."""

from __future__ import annotations

import functools
import os
import subprocess
import sys

# What the zygote's fork does (sandbox_worker.namespaces), tried once in a throwaway process.
NAMESPACE_PROBE = [sys.executable, "-I", "-B", "-m", "sandbox_worker", "--probe"]


@functools.cache
def namespace_problem() -> str | None:
    """Why the worker cannot have namespaces here, or None when it can (checked once per process)."""
    if os.geteuid() != 0:
        return "the grader is not running as root"
    probe = subprocess.run(NAMESPACE_PROBE, capture_output=True, text=True, timeout=30)
    if probe.returncode != 0:
        return f"new namespaces are refused here ({probe.stderr.strip()[-200:]})"
    return None
