"""The path policy: what a worker must never see, what its Python needs, and the folders closed to others."""

from __future__ import annotations

import functools
import os
from pathlib import Path

from ..config import AUTOGRADER_DIR, COURSE_DIR, REPO_ROOT, SOLUTIONS_DIR
from . import allowlist
from .limits import PRELOAD


def default_protected_paths() -> list[Path]:
    """What a student's code must never see: the instructor's folders, people's homes (the grader's
    own, /root, included) and /run, where local services keep their sockets.

    The worker's root holds only the allowlist, so these do not exist inside anyway; they are
    an extra check: one that lies inside a bound folder is covered there, and the worker
    reports each of them as hidden only after it has looked (see describe_isolation)."""
    return [
        SOLUTIONS_DIR,
        AUTOGRADER_DIR,
        REPO_ROOT / "tests",
        REPO_ROOT / "benchmarks",
        REPO_ROOT / ".git",
        COURSE_DIR,
        Path("/home"),
        Path("/root"),
        Path.home(),
        Path("/run"),
    ]


@functools.cache
def needed_paths(preload=PRELOAD) -> tuple[str, ...]:
    """The real paths the worker's Python needs: interpreter, libpython, standard library,
    virtualenv, site-packages, the preloaded packages and rlcourse (allowlist.python_paths).
    (Found once per set of libraries: every worker of a run asks for the same.)"""
    return tuple(sorted({os.path.realpath(path) for path in allowlist.python_paths(preload) if os.path.exists(path)}))


def closed_to_others(paths) -> list[str]:
    """The folders on the way to `paths` that other users cannot enter (such as /root, mode 700)."""
    closed = []
    for path in paths:
        for folder in [*reversed(Path(path).parents), Path(path)]:
            try:
                if not folder.stat().st_mode & 0o001 and str(folder) not in closed:
                    closed.append(str(folder))
            except OSError:
                pass
    return closed


def resolve(paths) -> list[str]:
    """The real paths of `paths`, each once, in order; the root folder is refused."""
    resolved = []
    for path in paths:
        real = os.path.realpath(os.fspath(path))
        if real == "/":
            raise ValueError("the root folder cannot be a protected path")
        if real not in resolved:
            resolved.append(real)
    return resolved
