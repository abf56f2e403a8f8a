"""Grading on several processes (`--workers N`): the same verdicts as one grader, every
submission once, and a failure on the instructor's side stops the run with its message."""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from types import SimpleNamespace

import pytest
from ps1_submissions import ASSIGNMENT

from autograder import config
from autograder.errors import GraderError
from autograder.grader import Grader
from autograder.kit import AssignmentKit
from autograder.pool import GradingPool

pytestmark = pytest.mark.timeout(300)


@pytest.fixture(scope="module")
def kit():
    return AssignmentKit.load(ASSIGNMENT)


def submission(student_id: str, notebook: Path):
    return SimpleNamespace(student_id=student_id, notebook=notebook)


def test_two_processes_grade_each_submission_once_as_one_grader_would(kit, zygotes):
    """Three submissions on two grading processes: each comes back once, with exactly the
    verdicts a grader in this process gives it."""
    stub, solution = config.release_notebook(ASSIGNMENT), config.source_notebook(ASSIGNMENT)
    submissions = [submission("a", stub), submission("b", solution), submission("c", stub)]
    with GradingPool(kit, 2, seed=3, zygotes=zygotes) as pool:
        results = {sub.student_id: result for sub, result in pool.grade(submissions)}
    assert sorted(results) == ["a", "b", "c"]
    here = Grader(kit, seed=3, zygotes=zygotes)
    try:
        for sub in submissions:
            assert results[sub.student_id].to_json() == here.grade(sub.student_id, sub.notebook).to_json()
    finally:
        here.close()
    assert results["b"].score == results["b"].max_score and results["a"].score == 0


def test_a_failing_reference_stops_the_run_with_its_message(kit, zygotes):
    """A reference that cannot run is the instructor's problem: GraderError with what it
    raised, and no submission is scored."""
    broken = dataclasses.replace(
        kit,
        reference_program=dataclasses.replace(
            kit.reference_program, cells=["raise RuntimeError('the reference is broken')"], origins=["given broken"]
        ),
    )
    with GradingPool(broken, 2, zygotes=zygotes) as pool:
        with pytest.raises(GraderError, match="the reference is broken"):
            list(pool.grade([submission("a", config.release_notebook(ASSIGNMENT))]))


def test_a_pool_needs_a_process(zygotes):
    with pytest.raises(ValueError, match="at least one"):
        GradingPool(None, 0, zygotes=zygotes)


def children_of(pid: int) -> list[int]:
    return [int(child) for child in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]


def test_one_zygote_started_ahead_serves_every_process_and_ends_with_the_pool(kit, own_zygotes):
    """The command starts the zygote before it imports the grader, for all its grading
    processes at once: each forks its workers from it, on a socket of its own, and the
    zygote ends with the pool."""
    own_zygotes.start_ahead(2, kit.preload)
    (zygote,) = own_zygotes.started_ahead
    stub = config.release_notebook(ASSIGNMENT)
    with GradingPool(kit, 2, zygotes=own_zygotes) as pool:
        results = list(pool.grade([submission("a", stub), submission("b", stub)]))
        assert len(results) == 2 and not own_zygotes.started_ahead
        # Each process keeps a reference and a spare worker alive between submissions.
        assert len(children_of(zygote.popen.pid)) >= 4
    assert zygote.popen.returncode is not None


def test_the_processes_take_every_submission_without_waiting_for_the_caller(kit, zygotes):
    """The command readies the gradebook between `grade()` and its first result, and
    records each result as it comes: the processes do not wait for it. Here one process
    takes the third of three submissions (so it has graded the first two) before anyone
    has asked for a result, and all three results are there when asked for."""
    stub = config.release_notebook(ASSIGNMENT)
    with GradingPool(kit, 1, zygotes=zygotes) as pool:
        graded = pool.grade([submission(name, stub) for name in ("a", "b", "c")])
        deadline = time.monotonic() + 120
        while pool._next_position.value < 3 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert pool._next_position.value == 3, "the process waited to be asked for a result"
        assert sorted((sub.student_id, result.score) for sub, result in graded) == [("a", 0.0), ("b", 0.0), ("c", 0.0)]


def test_a_pool_grades_one_batch_at_a_time(kit, zygotes):
    """A second grade() while the first is still under way would mix their submissions:
    it is refused; once the first has been iterated to the end, the next one runs."""
    stub = config.release_notebook(ASSIGNMENT)
    with GradingPool(kit, 2, zygotes=zygotes) as pool:
        first = pool.grade([submission("a", stub)])
        with pytest.raises(RuntimeError, match="still grading"):
            pool.grade([submission("b", stub)])
        assert [sub.student_id for sub, _ in first] == ["a"]
        second = pool.grade([submission("b", stub), submission("c", stub)])
        assert sorted(sub.student_id for sub, _ in second) == ["b", "c"]
