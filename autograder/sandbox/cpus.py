"""CPU placement: running the calling thread, and what it starts, on chosen CPUs for a while."""

from __future__ import annotations

import contextlib
import os


@contextlib.contextmanager
def on_cpus(cpus):
    """Run the calling thread on the CPUs `cpus` inside the block, then where it ran
    before. With None, or CPUs this process may not use, nothing changes. Affinity is
    per thread (other threads keep theirs), and a process started inside inherits it."""
    before, moved = os.sched_getaffinity(0), False
    if cpus:
        try:
            os.sched_setaffinity(0, cpus)
            moved = True
        except OSError:  # none of them is in this process's cpuset
            pass
    try:
        yield
    finally:
        if moved:
            os.sched_setaffinity(0, before)
