"""The zygotes that fork the workers: one per process and set of libraries, each ending with its sockets."""

from __future__ import annotations

from pathlib import Path

import pytest
from test_sandbox import small_worker

from autograder.sandbox.zygotes import Zygote

pytestmark = pytest.mark.timeout(120)


def parent_of(pid: int) -> int:
    return int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[1])


def test_workers_are_forked_by_one_zygote_per_process(zygotes):
    """Two workers of this process are forked by the same zygote (no fresh interpreter
    each), and a zygote ends as soon as the grader process closes its socket."""
    with small_worker(["x = 1"], zygotes=zygotes) as first, small_worker(["x = 2"], zygotes=zygotes) as second:
        zygote = zygotes.serving(())
        assert parent_of(first._process.popen.pid) == parent_of(second._process.popen.pid) == zygote.popen.pid
    private = Zygote(())
    private.close()
    assert private.popen.returncode is not None


def test_a_workers_collections_leave_out_what_its_zygote_imported(zygotes):
    """The zygote freezes what its libraries made (gc.freeze) before it forks: a worker's
    full collection then walks only the objects made since, and writes to none of the
    pages it shares with the zygote. With numpy imported, the frozen objects outnumber
    those the worker's collector tracks many times over."""
    cells = ["import gc\ndef counts():\n    return gc.get_freeze_count(), len(gc.get_objects())"]
    with small_worker(cells, preload=("numpy",), zygotes=zygotes) as worker:
        frozen, tracked = worker.request({"op": "function", "name": "counts", "args": [], "kwargs": {}}, 10)
    assert frozen > 5 * tracked, (frozen, tracked)
