"""Grading on several processes (`--workers N`): the same verdicts as one grader, every
submission once, and a failure on the instructor's side stops the run with its message."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from types import SimpleNamespace

import pytest

from autograder import config, sandbox
from autograder.grader import AssignmentKit, Grader, GraderError
from autograder.pool import GradingPool
from ps1_submissions import ASSIGNMENT

pytestmark = pytest.mark.timeout(300)


@pytest.fixture(scope="module")
def kit():
    return AssignmentKit.load(ASSIGNMENT)


def submission(student_id: str, notebook: Path):
    return SimpleNamespace(student_id=student_id, notebook=notebook)


def test_two_processes_grade_each_submission_once_as_one_grader_would(kit):
    """Three submissions on two grading processes: each comes back once, with exactly the
    verdicts a grader in this process gives it."""
    stub, solution = config.release_notebook(ASSIGNMENT), config.source_notebook(ASSIGNMENT)
    submissions = [submission("a", stub), submission("b", solution), submission("c", stub)]
    with GradingPool(kit, 2, seed=3) as pool:
        results = {sub.student_id: result for sub, result in pool.grade(submissions)}
    assert sorted(results) == ["a", "b", "c"]
    here = Grader(kit, seed=3)
    try:
        for sub in submissions:
            assert results[sub.student_id].to_json() == here.grade(sub.student_id, sub.notebook).to_json()
    finally:
        here.close()
    assert results["b"].score == results["b"].max_score and results["a"].score == 0


def test_a_failing_reference_stops_the_run_with_its_message(kit):
    """A reference that cannot run is the instructor's problem: GraderError with what it
    raised, and no submission is scored."""
    broken = dataclasses.replace(kit, reference_program=dataclasses.replace(
        kit.reference_program, cells=["raise RuntimeError('the reference is broken')"], origins=["given broken"]))
    with GradingPool(broken, 2) as pool:
        with pytest.raises(GraderError, match="the reference is broken"):
            list(pool.grade([submission("a", config.release_notebook(ASSIGNMENT))]))


def test_a_pool_needs_a_process():
    with pytest.raises(ValueError, match="at least one"):
        GradingPool(None, 0)


def children_of(pid: int) -> list[int]:
    return [int(child) for child in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]


def test_one_zygote_started_ahead_serves_every_process_and_ends_with_the_pool(kit):
    """The command starts the zygote before it imports the grader, for all its grading
    processes at once: each forks its workers from it, on a socket of its own, and the
    zygote ends with the pool."""
    sandbox.start_zygotes(2, kit.preload)
    (zygote,) = sandbox._started_ahead
    stub = config.release_notebook(ASSIGNMENT)
    with GradingPool(kit, 2) as pool:
        results = list(pool.grade([submission("a", stub), submission("b", stub)]))
        assert len(results) == 2 and not sandbox._started_ahead
        # Each process keeps a reference and a spare worker alive between submissions.
        assert len(children_of(zygote.popen.pid)) >= 4
    assert zygote.popen.returncode is not None


def test_grading_begins_when_grade_is_called_not_when_results_are_asked_for(kit):
    """The command readies the gradebook between `grade()` and its first result: the
    processes already grade meanwhile, so a result waits on the pipe before anyone has
    asked for one."""
    with GradingPool(kit, 1) as pool:
        graded = pool.grade([submission("a", config.release_notebook(ASSIGNMENT))])
        (connection,) = pool._connections
        assert connection.poll(120), "no result arrived without asking"
        assert [(sub.student_id, result.score) for sub, result in graded] == [("a", 0.0)]
