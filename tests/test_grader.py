"""The trusted grader on every assignment: full marks for the solution and for every correct
agent written another way, zero for the untouched student copy, every classic bug loses
the part it breaks (both under several seeds), and regrading gives the same verdicts.

Each assignment's submissions (its mutants, its variant) are in tests/<psN>_submissions.py.
"""

from __future__ import annotations

import ast
import sys
import time

import ps1_submissions
import ps2_submissions
import ps3_submissions
import ps4_submissions
import ps5_submissions
import pytest
from notebook_edits import parts_reached, write_submission
from xdist_groups import grader_group

from autograder import config
from autograder.kit import AssignmentKit

CASES = [ps1_submissions, ps2_submissions, ps3_submissions, ps4_submissions, ps5_submissions]

# With the reference's answers remembered, a whole submission grades well within this
# (measured: 1.5 s for ps1 to 10 s for ps4 on two busy cores). The bound only catches a
# part that became far slower.
GRADING_SECONDS = 30.0


def by_assignment(cases):
    """Parametrize `case` by the cases, each test in the group of its assignment's grader under seed 0."""
    return pytest.mark.parametrize(
        "case", [pytest.param(case, id=case.ASSIGNMENT, marks=grader_group(case.ASSIGNMENT)) for case in cases]
    )


def statuses(result) -> dict[str, str]:
    return {grade_id: part.status for grade_id, part in result.parts.items()}


@by_assignment(CASES)
def test_the_solution_gets_full_marks(grader_for, case):
    """The instructor's solution passes every part and earns every point, in namespaces;
    graded a second time (the reference's answers remembered), it is quick."""
    grader = grader_for(case.ASSIGNMENT)
    result = grader.grade("solution", config.source_notebook(case.ASSIGNMENT))
    assert statuses(result) == {part: "passed" for part in case.ALL_PARTS}, {
        p: r.message for p, r in result.parts.items()
    }
    assert result.score == result.max_score == case.TOTAL_POINTS
    assert "namespaces" in result.isolation
    start = time.monotonic()
    again = grader.grade("solution", config.source_notebook(case.ASSIGNMENT))
    assert again.score == again.max_score
    assert time.monotonic() - start < GRADING_SECONDS


@by_assignment(CASES)
def test_the_untouched_student_copy_gets_zero(grader_for, case):
    """The generated student copy earns nothing, and every part says why (failed or
    error), rather than crashing the grader."""
    result = grader_for(case.ASSIGNMENT).grade("stub", config.release_notebook(case.ASSIGNMENT))
    assert result.score == 0
    assert set(statuses(result)) == set(case.ALL_PARTS)
    assert set(statuses(result).values()) <= {"failed", "error"}
    assert all("NotImplementedError" in part.message for part in result.parts.values())


# Every verdict below must hold whatever seed the hidden tests draw their cases with.
SEEDS = (0, 1, 2)

VARIANTS = [
    pytest.param(
        case,
        variant,
        seed,
        id=f"{case.ASSIGNMENT}-{variant.name}-seed{seed}",
        marks=grader_group(case.ASSIGNMENT, seed),
    )
    for case in CASES
    for variant in case.VARIANTS
    for seed in SEEDS
]


@pytest.mark.parametrize("case, variant, seed", VARIANTS)
def test_a_correct_agent_written_differently_gets_full_marks(grader_for, tmp_path, case, variant, seed):
    """Each variant of each submissions module (other containers, loops, random calls,
    vectorised losses) passes, under each of the seeds, every part its edits can reach
    (`parts_reached`); the parts it leaves as the solution's are the solution's, which
    the next test grades under each seed."""
    path = write_submission(case.ASSIGNMENT, variant, tmp_path)
    grader = grader_for(case.ASSIGNMENT, seed)
    parts = parts_reached(case.ASSIGNMENT, variant, grader.kit.parts)
    assert parts, f"{variant.name} changes no part's behaviour"
    result = grader.grade(variant.name, path, parts=parts)
    assert statuses(result) == {part: "passed" for part in parts}, {
        p: r.message for p, r in result.parts.items() if r.status != "passed"
    }


def test_a_variant_reaches_the_parts_whose_code_it_changes():
    """parts_reached follows every name a part's code mentions: the solution itself reaches
    no part; ps4 estimators written another way reach the two parts that draw from them
    (the control variate samples an index with the estimators' helper) and none of the
    agents'; ps1's epsilon-greedy, which every agent inherits, reaches every part."""
    from notebook_edits import Submission

    ps4_parts = AssignmentKit.load(ps4_submissions.ASSIGNMENT).parts
    assert parts_reached(ps4_submissions.ASSIGNMENT, Submission("solution"), ps4_parts) == ()
    bisect = next(v for v in ps4_submissions.VARIANTS if v.name == "bisect_estimators")
    assert parts_reached(ps4_submissions.ASSIGNMENT, bisect, ps4_parts) == ("estimators", "control_variate")
    numpy_actions = next(v for v in ps1_submissions.VARIANTS if v.name == "numpy_str_actions")
    assert (
        parts_reached(ps1_submissions.ASSIGNMENT, numpy_actions, AssignmentKit.load(ps1_submissions.ASSIGNMENT).parts)
        == ps1_submissions.ALL_PARTS
    )


@pytest.mark.parametrize(
    "case, seed",
    [
        pytest.param(case, seed, id=f"{case.ASSIGNMENT}-{seed}", marks=grader_group(case.ASSIGNMENT, seed))
        for seed in SEEDS
        if seed != 0
        for case in CASES
    ],
)
def test_the_solution_gets_full_marks_under_every_seed(grader_for, case, seed):
    """The solution earns every point whatever seed the hidden tests draw their cases
    with (seed 0 is the first test's)."""
    result = grader_for(case.ASSIGNMENT, seed).grade("solution", config.source_notebook(case.ASSIGNMENT))
    assert result.score == result.max_score == case.TOTAL_POINTS, {
        p: r.message for p, r in result.parts.items() if r.status != "passed"
    }


MUTANTS = [
    pytest.param(
        case, mutant, seed, id=f"{case.ASSIGNMENT}-{mutant.name}-seed{seed}", marks=grader_group(case.ASSIGNMENT, seed)
    )
    for case in CASES
    for mutant in case.MUTANTS
    for seed in SEEDS
]


@pytest.mark.parametrize("case, mutant, seed", MUTANTS)
def test_each_classic_bug_loses_its_part(grader_for, tmp_path, case, mutant, seed):
    """A solution with one classic bug loses the part that bug breaks, with a message,
    under each of the seeds."""
    path = write_submission(case.ASSIGNMENT, case.mutant_submission(mutant), tmp_path)
    result = grader_for(case.ASSIGNMENT, seed).grade(mutant.name, path, parts=mutant.loses)
    for part in mutant.loses:
        assert result.parts[part].status in ("failed", "error"), f"{mutant.name} kept {part} under seed {seed}"
        assert result.parts[part].message


@by_assignment(CASES)
def test_regrading_gives_the_same_verdicts(grader_for, tmp_path, case):
    """The same submission graded twice with the same seed gets the same verdicts,
    messages included."""
    grader = grader_for(case.ASSIGNMENT)
    path = write_submission(case.ASSIGNMENT, case.mutant_submission(case.MUTANTS[0]), tmp_path)
    first = grader.grade("again", path, parts=case.REGRADE_PARTS)
    second = grader.grade("again", path, parts=case.REGRADE_PARTS)
    assert first.to_json() == second.to_json()


@pytest.mark.parametrize("case", CASES, ids=lambda case: case.ASSIGNMENT)
def test_workers_have_every_library_the_reference_imports_before_it_runs(case):
    """Each library the assignment's program imports (outside the standard library) is
    one its workers preload, so no student is charged its import time; the first
    assignment's workers do without torch."""
    kit = AssignmentKit.load(case.ASSIGNMENT)
    imported = set()
    for cell in kit.reference_program.cells:
        for node in ast.walk(ast.parse(cell)):
            if isinstance(node, ast.Import):
                imported |= {alias.name.split(".")[0] for alias in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                imported.add(node.module.split(".")[0])
    preloaded = {name.split(".")[0] for name in kit.preload}
    assert imported - set(sys.stdlib_module_names) <= preloaded, f"{case.ASSIGNMENT} imports {sorted(imported)}"
    assert ("torch" in kit.preload) == ("torch" in imported)


@grader_group(ps2_submissions.ASSIGNMENT)
def test_the_gradient_through_the_target_is_named_in_the_feedback(grader_for, tmp_path):
    """ps2: the lecture's bug gets feedback that says what differed: the next state's
    weight moved."""
    case = ps2_submissions
    mutant = next(m for m in case.MUTANTS if m.name == "gradient through the target")
    path = write_submission(case.ASSIGNMENT, case.mutant_submission(mutant), tmp_path)
    message = grader_for(case.ASSIGNMENT).grade("full-gradient", path, parts=("update",)).parts["update"].message
    assert "the target must be a constant" in message, message


def test_the_reference_learning_in_its_own_worker_earns_what_the_grader_simulates():
    """ps1's reference runs its learning trials inside its worker (REFERENCE_HELPERS), in
    one request; that gives exactly the utility the grader gets by driving the same
    reference agent, step by step, through its simulation."""
    from autograder import in_kernel
    from autograder.hidden import ps1_mdp_review as hidden
    from autograder.replies import FINITE_NUMBER
    from autograder.session import KernelSession

    reference = KernelSession(in_kernel.reference_namespace(hidden.__name__.rsplit(".", 1)[-1]))
    for class_name, seed in (("ModelFreeMonteCarlo", 11), ("SARSA", 12), ("QLearning", 13)):
        settings = dict(
            actions=hidden.tram_action_table(hidden.MDP), discount=1.0, epsilon=0.4, learning_rate=0.1, seed=seed
        )
        driven, _ = hidden.mean_late_utility(reference, class_name, settings, simulation_seed=seed + 100)
        inside = reference.function(
            "_hidden_reference_late_utility", class_name, settings, seed + 100, returns=FINITE_NUMBER
        )
        assert inside == driven and driven > -10, (class_name, inside, driven)


def test_ps3s_reference_learning_in_its_own_worker_earns_what_the_grader_simulates():
    """ps3's reference runs its learning trials inside its worker (REFERENCE_HELPERS), in
    one request; in each town that gives exactly the utility the grader gets by driving
    the same reference agent, step by step, through its simulation."""
    from autograder import in_kernel
    from autograder.hidden import ps3_learning as learning
    from autograder.hidden.common import late_mean_utility, simulate_remote_runs
    from autograder.session import KernelSession

    reference = KernelSession(in_kernel.reference_namespace("ps3_policy_gradient"))
    trials = 60
    runs = [learning.learning_run(reference, town, 21, 22, trials) for town in learning.TOWNS]
    for town, run, simulation in zip(learning.TOWNS, runs, simulate_remote_runs(runs), strict=True):
        driven = late_mean_utility(simulation)
        inside = learning.reference_late_utility(reference, town, 21, 22, trials)
        assert inside == driven and driven > -10, (town, inside, driven)
