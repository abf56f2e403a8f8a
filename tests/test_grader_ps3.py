"""The trusted grader on ps3_policy_gradient: full marks for the solution and for a correct
agent written another way, zero for the untouched student copy, and every classic bug
(the lecture code's two among them) loses the part it breaks."""

from __future__ import annotations

import time

import pytest

from autograder import config
from autograder.grader import AssignmentKit, Grader
from notebook_edits import write_submission
from ps3_submissions import ALL_PARTS, ASSIGNMENT, MUTANTS, VARIANT, mutant_submission

# A submission of this assignment grades in well under this many seconds on two cores
# (measured for the solution with the reference's answers remembered: 6.5 to 8 s on a
# loaded two-core machine, most of it the 2400 rollouts of the learning part).
GRADING_SECONDS = 30.0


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
    """The instructor's solution passes every part and earns every point; graded a
    second time (the reference's answers remembered), it is quick."""
    result = grader.grade("solution", config.source_notebook(ASSIGNMENT))
    assert statuses(result) == {part: "passed" for part in ALL_PARTS}, {p: r.message for p, r in result.parts.items()}
    assert result.score == result.max_score == 10
    start = time.monotonic()
    again = grader.grade("solution", config.source_notebook(ASSIGNMENT))
    assert again.score == again.max_score
    assert time.monotonic() - start < GRADING_SECONDS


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
    """Masked logits and log_softmax, torch.multinomial, the utility accumulated
    backwards, other buffers: still full marks, whatever seed the hidden tests use."""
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


def test_regrading_gives_the_same_verdicts(grader, tmp_path):
    """The same submission graded twice with the same seed gets the same verdicts,
    messages included."""
    mutant = MUTANTS[0]
    path = write_submission(ASSIGNMENT, mutant_submission(mutant), tmp_path)
    first = grader.grade("again", path, parts=("policy", "feedback"))
    second = grader.grade("again", path, parts=("policy", "feedback"))
    assert first.to_json() == second.to_json()
