"""The launch command: what a worker is started with (configuration, environment, pipes) and the file-name rule."""

from __future__ import annotations

import os

from sandbox_worker import wire

from . import allowlist, cgroups
from .limits import CLEAN_ENVIRONMENT, Limits


def worker_config(
    *,
    limits: Limits,
    isolate: bool,
    uid: int | None,
    protected_paths: list[str],
    preload: tuple[str, ...],
    seed: int,
    cpu: int | None,
    workdir: str,
    group: cgroups.Group | None = None,
) -> dict:
    """What the worker's `run` (sandbox_worker.worker) needs to know.

    isolate: whether the worker gets namespaces of its own (and so a root built from the allowlist).
    """
    return {
        "cgroup": list(group.folders) if group is not None else [],
        "isolate": isolate,
        "uid": uid,
        "gid": uid,
        "root": None
        if not isolate
        else {**allowlist.worker_root(preload, tuple(protected_paths)), "files": allowlist.etc_files(uid, workdir)},
        "hide": protected_paths,
        "workdir": workdir,
        "folder_bytes": limits.folder_bytes,
        "limits": {
            field: getattr(limits, field)
            for field in ("memory_bytes", "cpu_seconds", "file_bytes", "processes", "open_files", "output_bytes")
        },
        "preload": list(preload),
        "seed": seed,
        "cpu": cpu,
    }


def worker_environment(workdir: str, *, isolate: bool) -> dict[str, str]:
    """A clean environment: nothing of the grader's, one thread for the numeric libraries."""
    return {**CLEAN_ENVIRONMENT, "HOME": workdir, "TMPDIR": "/tmp" if isolate else workdir}


def pipes() -> tuple[dict[str, int], dict[str, int]]:
    """Three pipes, as (the grader's ends, the worker's ends), each by name."""
    requests_r, requests_w = os.pipe()
    replies_r, replies_w = os.pipe()
    status_r, status_w = os.pipe()
    return (
        {"requests": requests_w, "replies": replies_r, "status": status_r},
        {"requests": requests_r, "replies": replies_w, "status": status_w},
    )


def check_file(name, data) -> None:
    """A file for the working folder: a relative path without `..`, and bytes."""
    if not wire.is_file_name(name):
        raise ValueError(f"a file name must be a relative path without '..', not {name!r}")
    if not isinstance(data, bytes):
        raise TypeError(f"the content of {name} must be bytes")
