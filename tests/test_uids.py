"""The workers' uids: each handed out once at a time, across every process of every grader."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from autograder.sandbox.uids import Uids, account_exists

pytestmark = pytest.mark.timeout(120)


def test_a_uid_handed_out_is_skipped_by_every_other_process():
    """A uid handed out to a worker is claimed across processes before any process runs
    as it: another process (a second grading process, a second grader) looking for a free
    uid passes over the uids this one holds, wherever its search starts, and may take
    them once they are released. (Uids outside the workers' range, so that no other test's
    workers are in the way.)"""
    uids = range(62100, 62103)
    if any(account_exists(uid) for uid in uids):
        pytest.skip("an account uses one of the test's uids")
    ours = Uids(uids)
    # The other process's search starts where this process's would: it must still skip them.
    start = os.getpid() * 7 % len(uids)
    held = [ours.allocate(), ours.allocate()]
    assert held == [uids[start], uids[(start + 1) % len(uids)]]
    free = uids[(start + 2) % len(uids)]
    other = (
        f"import os; from autograder.sandbox.uids import Uids; theirs = Uids(range({uids.start}, {uids.stop})); "
        f"os.getpid = lambda: {os.getpid()}\n"
        "for _ in range(2):\n    print(theirs.allocate(), flush=True)"
    )

    def other_process_takes() -> tuple[list[int], str]:
        done = subprocess.run([sys.executable, "-c", other], capture_output=True, text=True, timeout=60)
        return [int(uid) for uid in done.stdout.split()], done.stderr

    taken, error = other_process_takes()
    assert taken == [free] and "every uid in 62100-62102 is in use" in error
    ours.release(held[0])
    taken, error = other_process_takes()
    assert taken == [held[0], free], error
    ours.release(held[1])
