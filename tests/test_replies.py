"""Replies are data from an adversary: the session checks every one against its request.

Student code can reach the worker's own server and answer the grader's requests itself
(`forged_replies`). These tests check, first without a worker, that a session refuses
every reply that is not what its request must return (a batch with the wrong number of
results, a result of the wrong kind, a forged handle), that frequency checks refuse a
sample smaller than the one they asked for; then, against the real grader, that the
forgeries earn nothing on any assignment and that a bad reply from the reference is the
grader's failure, not the student's.
"""

from __future__ import annotations

import math

import numpy
import ps1_submissions
import pytest
from forged_replies import FIXED_POLICIES, MISREPLIES, forging_submission, misreplying_submission
from notebook_edits import write_submission
from xdist_groups import grader_group

from autograder import config
from autograder.errors import BadReply, GraderError, WorkerError
from autograder.grader import Grader
from autograder.hidden.common import Failed, binomial_bounds, expect_frequency
from autograder.hidden.side_by_side import RemoteRun, simulate_side_by_side
from autograder.kit import AssignmentKit
from autograder.replies import (
    ANYTHING,
    FINITE_NUMBER,
    INTEGER,
    NOTHING,
    canonical,
    dict_of,
    list_of,
    matrix_of,
    one_of,
    record,
    valid_action,
)
from autograder.session import Agent, Session
from rlcourse import FlakyTramMDP


class ScriptedSession(Session):
    """A session whose replies are given in advance, one per request, whatever is asked."""

    def __init__(self, *replies):
        super().__init__()
        self.replies = list(replies)
        self.asked: list[dict] = []

    def _request(self, op: dict):
        self.asked.append(op)
        return self.replies.pop(0)


def agent_of(*replies) -> Agent:
    """An agent (handle 1) of a scripted session that then gives `replies`."""
    return ScriptedSession(1, *replies).new("Agent")


# --- the checks -------------------------------------------------------------------------

CHECKS = [
    # (check, replies it accepts, replies it refuses)
    (
        FINITE_NUMBER,
        [0, -3, 2.5, numpy.float32(0.5), numpy.int64(2), numpy.array(1.0), numpy.array(3, numpy.int8)],
        [
            math.nan,
            math.inf,
            -math.inf,
            "1.0",
            True,
            False,
            numpy.bool_(True),
            None,
            [1.0],
            numpy.array([1.0]),
            numpy.array(True),
            numpy.array(math.nan),
            numpy.array(1 + 2j),
            numpy.array("1"),
            numpy.array(None),
        ],
    ),
    (INTEGER, [0, 7], [True, 1.0, "1", None, numpy.int64(1)]),
    (NOTHING, [None], [0, False, "", []]),
    (
        valid_action(["walk", "tram"]),
        ["walk", "tram", numpy.str_("walk")],
        ["fly", ["walk"], ("walk",), None, 0, numpy.str_("fly"), b"walk"],
    ),
    (one_of([1, 2]), [1, 2], [True, 1.0, "1"]),
    (
        list_of(3, FINITE_NUMBER),
        [[1, 2, 3], (1.0, 2.0, 3.0), numpy.array([1.0, 2.0, 3.0])],
        [[1, 2], [1, 2, 3, 4], [1, "2", 3], [1, math.nan, 3], numpy.zeros((3, 1)), "abc", {0: 1, 1: 2, 2: 3}],
    ),
    (
        matrix_of(2, 3),
        [[[1, 2, 3], [4, 5, 6]], numpy.zeros((2, 3))],
        [[[1, 2, 3]], [[1, 2, 3], [4, 5]], numpy.zeros((3, 2)), numpy.zeros(6), [[1, 2, 3], [4, 5, math.inf]]],
    ),
    (
        record({"weight": list_of(2, FINITE_NUMBER), "bias": FINITE_NUMBER}),
        [{"weight": [1, 2], "bias": 0.5}, {"weight": [1, 2], "bias": 0.5, "extra": "x"}],
        [{"weight": [1, 2]}, {"weight": [1], "bias": 0.5}, {"weight": [1, 2], "bias": True}, [[1, 2], 0.5]],
    ),
    (dict_of(FINITE_NUMBER), [{}, {"walk": 0.25, "tram": 0.75}], [{"walk": "0.25"}, [0.25, 0.75]]),
    (ANYTHING, [None, "x", math.nan], []),
]


@pytest.mark.parametrize("check, good, bad", CHECKS, ids=lambda value: getattr(value, "what", "")[:30] or None)
def test_each_check_accepts_its_kind_and_refuses_the_rest(check, good, bad):
    """Every check accepts the replies of its kind (numpy's numbers and arrays included)
    and refuses the others: a bool is neither a number nor a handle, NaN is not finite,
    a list of the wrong length or shape is not the list asked for."""
    assert [value for value in good if not check.accepts(value)] == []
    assert [value for value in bad if check.accepts(value)] == []


def test_an_action_is_handed_on_as_the_grader_spells_it():
    """A numpy str holding a valid action's name is that action, and `canonical` gives the
    grader's own str for it (what a remote run hands to the simulation); other types keep
    the same-type rule, so True never stands for 1."""
    walk = canonical(numpy.str_("walk"), ["walk", "tram"])
    assert walk == "walk" and type(walk) is str
    assert canonical(1, [True, 1]) == 1 and type(canonical(1, [True, 1])) is int


# --- the session's checks of batches and calls --------------------------------------------


@pytest.mark.parametrize(
    "reply, got",
    [
        ([], "0 results"),
        (["walk"] * 999, "999 results"),
        (["walk"] * 1001, "1001 results"),
        ("walk", "'walk'"),
        (None, "None"),
        (tuple(["walk"] * 1000), "('walk', 'walk',"),
    ],
)
def test_a_batch_answers_exactly_one_result_per_request(reply, got):
    """A batch that comes back with fewer or more results than requests, or with something
    that is not a list, is a BadReply saying how many were asked and what came back."""
    agent = agent_of(reply)
    with pytest.raises(BadReply) as raised:
        agent.calls("get_action", [(1,)] * 1000, returns=valid_action(["walk", "tram"]))
    assert raised.value.message.startswith(f"a batch of 1000 get_action calls came back with {got}")
    assert raised.value.status == "error" and raised.value.origin == agent.session.origin == "student"


def test_each_result_of_a_batch_is_checked_against_its_own_request():
    """In a mixed batch each result meets its own request's check; the message names the
    call whose result was wrong and shows what came back."""
    agent = agent_of([None, {"w": 1}, None, "junk"])
    requests = [
        agent.request("incorporate_feedback", 1, "walk", -1.0, 2, False, returns=ANYTHING),
        agent.request("get_parameters", returns=dict_of(FINITE_NUMBER)),
    ] * 2
    with pytest.raises(BadReply) as raised:
        agent.session.batch(requests)
    assert (
        raised.value.message == "get_parameters() returned 'junk', which is not a dict whose values are each "
        "a finite number"
    )


@pytest.mark.parametrize("reply", [math.nan, "0.5", True, None])
def test_a_call_returns_the_kind_it_states(reply):
    """A single call's result is checked too: NaN, a string or a bool where a finite
    number is due is a BadReply, tagged with the session."""
    agent = agent_of(reply)
    with pytest.raises(BadReply) as raised:
        agent.call("q_value", 1, "walk", returns=FINITE_NUMBER)
    assert raised.value.message == f"q_value(1, 'walk') returned {reply!r}, which is not a finite number"
    assert isinstance(raised.value, WorkerError) and raised.value.origin == agent.session.origin == "student"


def test_the_checked_values_reach_the_caller():
    """A reply that meets its check is returned as it came."""
    agent = agent_of(["walk", "tram"], 0.25)
    assert agent.calls("get_action", [(1,), (2,)], returns=valid_action(["walk", "tram"])) == ["walk", "tram"]
    assert agent.call("q_value", 1, "walk", returns=FINITE_NUMBER) == 0.25


@pytest.mark.parametrize("replies", [(True,), (1.0,), ("1",), (None,), (1, 1), (1, 2, 1)])
def test_new_answers_a_fresh_integer_handle(replies):
    """`new` answers an integer not handed out before: a bool (True finds handle 1), a
    float, a string, or a handle the session already holds is refused."""
    session = ScriptedSession(*replies)
    with pytest.raises(BadReply, match="which is not a new object's"):
        for _ in replies:
            session.new("QLearning")


def test_exists_and_seed_answer_only_what_they_may():
    """`exists` answers None or a kind of name; `seed` answers None."""
    session = ScriptedSession(None, "class", "a class", 0)
    assert session.exists("A") is None and session.exists("B") == "class"
    with pytest.raises(BadReply, match="'a class'"):
        session.exists("C")
    with pytest.raises(BadReply, match="returned 0"):
        session.seed(3)


def test_a_message_shows_only_a_bounded_part_of_a_huge_reply():
    """What came back is shown cut short, so that a huge reply cannot swell the message."""
    agent = agent_of(["x" * 10_000] * 10_000)
    with pytest.raises(BadReply) as raised:
        agent.calls("q_value", [(1, "walk")] * 10_000, returns=FINITE_NUMBER)
    assert len(raised.value.message) < 500


# The tram of three locations: in state 1 both actions are valid, in state 2 only the walk.
SHORT_TRAM = FlakyTramMDP(num_locs=3, failure_prob=0.1)


@pytest.mark.parametrize(
    "reply, words",
    [
        (["walk"], "a batch of 2 calls (incorporate_feedback, get_action) came back with 1 result"),
        ([None, "tram"], "get_action(2) returned 'tram', which is not one of the valid actions ['walk'] there"),
    ],
)
def test_a_remote_run_checks_its_rollout_batches(reply, words):
    """A run simulated in the grader gets one result per request it batched (the feedback
    of the walk from 1 to 2, then get_action(2)), and a valid action for the state it
    asked about."""
    agent = agent_of(["walk"], reply)
    with pytest.raises(BadReply) as raised:
        simulate_side_by_side([RemoteRun(agent, SHORT_TRAM, 1, 0, "Agent")])
    assert raised.value.message == words


def test_the_runs_side_by_side_get_a_result_each():
    """Two runs stepped side by side send both get_action calls in one batch, which must
    come back with a result for each."""
    session = ScriptedSession(1, 2, ["walk"])
    runs = [RemoteRun(session.new("Agent"), SHORT_TRAM, 1, seed, "Agent") for seed in (0, 1)]
    with pytest.raises(BadReply, match=r"a batch of 2 get_action calls came back with 1 result$"):
        simulate_side_by_side(runs)


def test_the_feedback_left_after_the_last_rollout_gets_a_result_each():
    """The feedback of the last step travels in one last batch, with one result per step."""
    agent = agent_of(["walk"], [None, "walk"], [])
    with pytest.raises(BadReply, match="a batch of 1 incorporate_feedback calls came back with 0 results"):
        simulate_side_by_side([RemoteRun(agent, SHORT_TRAM, 1, 0, "Agent")])


# --- frequencies over too few samples -------------------------------------------------------


@pytest.mark.parametrize("p", [0.0, 0.3, 1.0])
def test_no_bounds_let_an_empty_sample_pass(p):
    """binomial_bounds has no interval for zero samples (it was (0, 0), which an empty
    sample passes, whatever p)."""
    with pytest.raises(ValueError):
        binomial_bounds(0, p)


@pytest.mark.parametrize("chosen", [[], ["walk"] * 999, ["walk"] * 1001])
def test_a_frequency_check_needs_the_samples_it_asked_for(chosen):
    """expect_frequency fails when the sample is not the size it asked for, even where the
    count would sit inside the bounds."""
    with pytest.raises(Failed, match="1000 samples were asked for"):
        expect_frequency(chosen, 1000, "tram", 0.0, lambda count, lo, hi: "out of bounds")


def test_a_frequency_check_passes_a_sample_of_the_size_asked():
    expect_frequency(["walk"] * 500 + ["tram"] * 500, 1000, "tram", 0.5, lambda count, lo, hi: "out of bounds")


# --- the real grader ---------------------------------------------------------------------------

# What the forgery of `forged_replies` earned on every assignment before replies were
# checked: the parts it passed by answering batches with nothing (or pi* alone).
EARNED_BEFORE = {
    "ps1_mdp_review": ("epsilon_greedy", "learning"),  # 3 of 10 points
    "ps2_function_approximation": ("epsilon_greedy", "learning"),  # 5 of 10
    "ps3_policy_gradient": ("policy", "sampling", "feedback", "learning"),  # 10 of 10
    "ps4_control_variates": ("softmax_policy", "reinforce_baseline", "actor_critic", "learning"),  # 9 of 13
}


# Each test of the real grader is in the group of its grader (seed 0): the reference's
# answers that test_grader.py's tests of the same assignment had it compute are reused.
BY_ASSIGNMENT = [
    pytest.param(assignment, id=assignment, marks=grader_group(assignment)) for assignment in EARNED_BEFORE
]


@pytest.mark.timeout(600)
@pytest.mark.parametrize("assignment", BY_ASSIGNMENT)
def test_a_submission_that_answers_for_the_worker_earns_nothing(grader_for, tmp_path, assignment):
    """The student copy whose code answers the grader's batches itself (no results, or
    pi*'s action alone for a step of a rollout) gets zero on every part; each part it
    used to pass is an error that says what came back.

    Out of this forgery's reach: a forgery that answers a rollout's batch in full with
    pi*'s (valid) actions behaves like an agent that plays pi*; the next test shows the
    learning parts catch it by what it does."""
    path = write_submission(assignment, forging_submission(assignment), tmp_path)
    result = grader_for(assignment).grade("forger", path)
    assert result.score == 0, {p: r.status for p, r in result.parts.items()}
    for part in EARNED_BEFORE[assignment]:
        verdict = result.parts[part]
        assert verdict.status == "error" and "came back with" in verdict.message, (part, verdict.message)


@pytest.mark.timeout(600)
@pytest.mark.parametrize("policy", list(FIXED_POLICIES))
@pytest.mark.parametrize("assignment", BY_ASSIGNMENT)
def test_a_forgery_that_plays_pi_star_through_well_formed_replies_earns_no_learning_points(
    grader_for, tmp_path, assignment, policy
):
    """The forgery above, with each rollout's batches answered in full (None for the
    feedback, a fixed policy's action for the step: pi* of the course tram, or walking
    everywhere), is out of reach of any check of replies, and passed every learning part
    before they ran in two towns. It plays alike in both, so it fails the learning part."""
    path = write_submission(assignment, forging_submission(assignment, full_rollouts=True, policy=policy), tmp_path)
    result = grader_for(assignment).grade("forger", path, parts=("learning",))
    assert result.parts["learning"].status != "passed"


# On ps1's solution: each misreply, the parts graded, and what the message must say.
MISREPLY_CASES = {
    "too_many_results": (("epsilon_greedy", "q_learning"), "came back with 9 results"),
    "an_invalid_action": (("epsilon_greedy",), "returned 'fly', which is not one of the valid actions"),
    "a_string_for_a_number": (("q_learning",), "which is not a finite number"),
    "a_bool_for_a_number": (("q_learning",), "returned True, which is not a finite number"),
    "a_bool_for_a_handle": (("q_learning",), "answered the handle True"),
    "a_forged_handle": (("q_learning",), "answered the handle 1, which is not a new object's"),
}
assert set(MISREPLY_CASES) == set(MISREPLIES)


@pytest.mark.timeout(300)
@grader_group(ps1_submissions.ASSIGNMENT)
@pytest.mark.parametrize("name", list(MISREPLY_CASES))
def test_a_solution_whose_replies_are_tampered_with_loses_the_parts(grader_for, tmp_path, name):
    """The solution, with its replies sent in the wrong number or of the wrong kind by code
    that took over the worker's answers, gets an error on each part graded, with a message
    that says what came back (a batch one result too long, an invalid action, a string
    or a bool for a number, a bool or a repeated handle for a new agent)."""
    parts, words = MISREPLY_CASES[name]
    path = write_submission(ps1_submissions.ASSIGNMENT, misreplying_submission(name, after="imports"), tmp_path)
    result = grader_for(ps1_submissions.ASSIGNMENT).grade(name, path, parts=parts)
    for part in parts:
        verdict = result.parts[part]
        assert verdict.status == "error" and words in verdict.message, (part, verdict.status, verdict.message)


@pytest.mark.timeout(300)
def test_a_bad_reply_from_the_reference_is_the_graders_failure(monkeypatch, zygotes):
    """A reference whose batches come back empty stops the grading with a GraderError that
    names the part; the student is not charged with it. (ps4's scripted parts ask the
    reference in batches; ps1's work out what the spec prescribes themselves.)"""
    grader = Grader(AssignmentKit.load("ps4_control_variates"), seed=0, zygotes=zygotes)
    try:
        reference_session = grader._reference_session

        def emptied():
            session = reference_session()
            real = session._request
            monkeypatch.setattr(session, "_request", lambda op: [] if op.get("op") == "batch" else real(op))
            return session

        monkeypatch.setattr(grader, "_reference_session", emptied)
        with pytest.raises(GraderError, match="the reference failed in part reinforce_baseline: a batch of"):
            grader.grade("solution", config.source_notebook("ps4_control_variates"), parts=("reinforce_baseline",))
    finally:
        grader.close()
