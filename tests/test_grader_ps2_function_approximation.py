"""The trusted grader on ps2_function_approximation: full marks for the solution and for a
correct agent written another way, zero for the untouched student copy, and every classic
bug (the lecture's gradient through the target among them) loses the part it breaks."""

from __future__ import annotations

import time

import pytest

from autograder import config
from autograder.grader import AssignmentKit, Grader
from notebook_edits import write_submission
from ps2_function_approximation_submissions import ALL_PARTS, ASSIGNMENT, MUTANTS, VARIANT, mutant_submission

# Grading one submission, all parts, once the reference has answered (its answers are
# remembered), worker start included: measured at about 10 s on two cores that other jobs
# kept busy (load average 13). The bound only catches a part that became far slower.
SECONDS_PER_SUBMISSION = 30.0


@pytest.fixture(scope="module")
def kit():
    return AssignmentKit.load(ASSIGNMENT)


@pytest.fixture(scope="module")
def grader(kit):
    grader = Grader(kit, seed=0)
    yield grader
    grader.close()


def statuses(result) -> dict[str, str]:
    return {grade_id: part.status for grade_id, part in result.parts.items()}


def test_the_solution_gets_full_marks(grader):
    """The instructor's solution passes every part and earns every point."""
    result = grader.grade("solution", config.source_notebook(ASSIGNMENT))
    assert statuses(result) == {part: "passed" for part in ALL_PARTS}, {p: r.message for p, r in result.parts.items()}
    assert result.score == result.max_score == 10


def test_grading_a_submission_is_fast(grader):
    """With the reference's answers remembered, a whole submission grades within the bound."""
    grader.grade("warm-up", config.source_notebook(ASSIGNMENT))
    started = time.monotonic()
    result = grader.grade("timed", config.source_notebook(ASSIGNMENT))
    elapsed = time.monotonic() - started
    assert result.score == result.max_score
    assert elapsed < SECONDS_PER_SUBMISSION, f"grading took {elapsed:.1f} s"


def test_the_untouched_student_copy_gets_zero(grader):
    """The generated student copy earns nothing, and every part says why (failed or
    error), rather than crashing the grader."""
    result = grader.grade("stub", config.release_notebook(ASSIGNMENT))
    assert result.score == 0
    assert set(statuses(result)) == set(ALL_PARTS)
    assert set(statuses(result).values()) <= {"failed", "error"}
    assert all("NotImplementedError" in part.message for part in result.parts.values())


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_correct_agent_written_differently_gets_full_marks(kit, tmp_path, seed):
    """A batched forward pass, other random calls, the target from .item(), the loss from
    torch.nn.functional: still full marks, whatever seed the hidden tests use."""
    grader = Grader(kit, seed=seed)
    try:
        result = grader.grade("variant", write_submission(ASSIGNMENT, VARIANT, tmp_path))
    finally:
        grader.close()
    assert result.score == result.max_score, {p: r.message for p, r in result.parts.items() if r.status != "passed"}


@pytest.mark.parametrize("mutant", MUTANTS, ids=lambda m: m.name)
def test_each_classic_bug_loses_its_part(grader, tmp_path, mutant):
    """A solution with one classic bug loses the part that bug breaks, with a message."""
    result = grader.grade(mutant.name, write_submission(ASSIGNMENT, mutant_submission(mutant), tmp_path),
                          parts=mutant.loses)
    for part in mutant.loses:
        assert result.parts[part].status in ("failed", "error"), f"{mutant.name} kept {part}"
        assert result.parts[part].message


def test_the_gradient_through_the_target_is_named_in_the_feedback(grader, tmp_path):
    """The lecture's bug gets feedback that says what differed: the next state's weight moved."""
    mutant = next(m for m in MUTANTS if m.name == "gradient through the target")
    result = grader.grade("full-gradient", write_submission(ASSIGNMENT, mutant_submission(mutant), tmp_path),
                          parts=("update",))
    message = result.parts["update"].message
    assert "the target must be a constant" in message, message
