"""Hidden tests of ps4_control_variates: estimators, a softmax policy, REINFORCE, actor-critic.

Estimators of a mean, a softmax policy, REINFORCE with rewards-to-go and a learned
baseline, and a one-step actor-critic.

Every part judges behaviour, never one implementation:
- `estimators`, `control_variate` (ps4_estimators.py): the exact mean, and the sample mean and sample
  variance of many draws of each estimator (one round trip per batch, through the
  notebook's locked `draw_samples`) against the estimator's exact mean and variance,
  computed by enumerating its outcomes (ps4_moments.py); one seed gives one sample;
- `softmax_policy`: the policy's probabilities against the softmax of the logits the
  test writes into it, for either order of all_actions and on a tram of another size,
  its action frequencies against those probabilities, and one seed gives one choice;
- `reinforce_baseline`, `actor_critic`: every parameter after every step of scripted
  rollouts from random initial parameters, against the reference fed the same script;
- `learning`: both agents in two towns whose best policies differ (ps4_learning.py).
"""

from __future__ import annotations

import math
import random

from rlcourse import FlakyTramMDP

from ..replies import ANYTHING, FINITE_NUMBER, dict_of, matrix_of, record, valid_action
from ..session import Agent, Session
from .common import (
    Failed,
    Part,
    close,
    describe_step,
    expect,
    expect_frequency,
    expect_same_seed_alike,
    scripted_rollout,
    tram_action_table,
)
from .ps4_estimators import check_control_variate, check_estimators
from .ps4_learning import REFERENCE_HELPERS, check_learning  # noqa: F401 (the grader reads REFERENCE_HELPERS)

MDP = FlakyTramMDP(num_locs=6, failure_prob=0.1)
# A tram the agent is told about but the notebook's `mdp` is not (8 locations: the tram is
# valid in state 4, states 6 and 7 are not the end): an agent that reads the notebook's
# mdp.actions or mdp.states instead of its own self.actions and self.states shows on it.
LARGER_MDP = FlakyTramMDP(num_locs=8, failure_prob=0.1)
ACTION_NAMES = ["walk", "tram"]
# Both orders of all_actions: row i of theta is the logits of all_actions[i], so a policy
# that takes the first len(valid) logits instead of the rows of its valid actions shows.
ACTION_ORDERS = (("walk", "tram"), ("tram", "walk"))

# --- agents: settings, parameters ---------------------------------------------------

PARAMETER_NAMES = ("policy.weight", "value.weight")
# action_probabilities(state): numbers keyed by action; which actions is the part's to judge.
PROBABILITIES = dict_of(FINITE_NUMBER)
# float32 torch: student and reference add the same terms, maybe in another order.
TORCH_TOLERANCE = 1e-5


def parameters_shape(mdp: FlakyTramMDP):
    """What the locked get_parameters returns: theta (a row per action, a column per
    state) and w."""
    return record(
        {
            "policy.weight": matrix_of(len(ACTION_NAMES), len(mdp.states())),
            "value.weight": matrix_of(1, len(mdp.states())),
        }
    )


def agent_settings(mdp: FlakyTramMDP, rng: random.Random, order=ACTION_NAMES, **fixed) -> dict:
    settings = dict(
        actions=tram_action_table(mdp),
        states=mdp.states(),
        all_actions=list(order),
        discount=rng.choice([0.5, 0.8, 0.9]),
        learning_rate=rng.choice([0.1, 0.25, 0.5]),
        value_learning_rate=rng.choice([0.1, 0.3, 0.5]),
        seed=rng.randrange(2**31),
    )
    settings.update(fixed)
    return settings


def describe_settings(settings: dict) -> str:
    shown = ", ".join(f"{k}={settings[k]}" for k in ("all_actions", "discount", "learning_rate", "value_learning_rate"))
    return f"{shown}, on a tram with {len(settings['states'])} locations"


def random_parameters(mdp: FlakyTramMDP, rng: random.Random, gap: tuple[float, float] = (0.1, 1.2)) -> dict:
    """Initial parameters with every entry nonzero (the end state's too, so a critic that
    bootstraps from the end shows), and the two logits of each state `gap` apart (so the
    probabilities of a two-action state are never 1/2, and differ when rows are swapped)."""
    n = len(mdp.states())

    def signed(lo, hi):
        return rng.choice([-1, 1]) * rng.uniform(lo, hi)

    def apart(z):
        while True:
            other = round(z + signed(*gap), 3)
            if abs(other) >= 0.05:  # nonzero
                return other

    first = [round(signed(0.1, 0.6), 3) for _ in range(n)]
    second = [apart(z) for z in first]
    return {"policy.weight": [first, second], "value.weight": [[-round(rng.uniform(0.5, 4.0), 3) for _ in range(n)]]}


def flat_parameters(values: dict) -> dict[str, float]:
    """{"policy.weight[0][3]": value, ...} for every parameter in `values`, what the
    agent's get_parameters() returned (a reply that parameters_shape accepted)."""
    return {
        f"{name}[{i}][{j}]": float(x)
        for name in PARAMETER_NAMES
        for i, row in enumerate(values[name])
        for j, x in enumerate(row)
    }


def describe_parameter(name: str, settings: dict) -> str:
    """ "policy.weight[1][2]" -> a reader's description."""
    if name.startswith("policy.weight"):
        row, column = (int(x) for x in name[len("policy.weight[") : -1].split("]["))
        return f"{name} (the logit of {settings['all_actions'][row]!r} in state {settings['states'][column]})"
    if name.startswith("value.weight"):
        column = int(name[len("value.weight[0][") : -1])
        return f"{name} (the critic's weight of state {settings['states'][column]})"
    return name


# --- softmax_policy -------------------------------------------------------------------

# get_action calls per state with two valid actions (30 where only one is valid). The
# logits are zero or 1.0 to 2.4 apart, so p = 1/2 or p in [0.731, 0.917]. False alarm:
# expect_frequency's exact binomial bounds, below 1e-8 per state with two actions (10 of
# them: below 1e-7 a grading; where one action is valid the bounds are exact, no alarm).
# Miss rates (exact binomial sums over these bounds, for gaps of 1.0 to 2.4): always the
# likelier action: 0 (1000 is above every upper bound, 962 at most); a uniform choice that
# ignores pi: Binomial(1000, 1/2) falls inside the bounds of p = 0.731 (648 to 809) with
# probability 2.8e-21, less for larger gaps; p and 1 - p swapped: below 5.8e-138.
CALLS_PER_STATE = 1000
# Calls of get_action(1) by two agents with one seed (expect_same_seed_alike), at theta = 0:
# two agents drawing from a shared generator agree on each with probability 1/2, on all
# of them with probability 2^-100 < 1e-30 (its miss rate; no false alarm).
SAME_SEED_CALLS = 100


def check_softmax_policy(student: Session, reference: Session, rng: random.Random) -> None:
    """pi(s) is the softmax of the valid actions' logits (rows all_actions.index(a), on a
    tram of any size); get_action samples from it with the agent's own generator."""
    cases = [
        (MDP, ACTION_ORDERS[0], None),
        (MDP, ACTION_ORDERS[1], (1.0, 2.4)),
        (LARGER_MDP, ACTION_ORDERS[0], (1.0, 2.4)),
    ]
    for mdp, order, gap in cases:
        settings = agent_settings(mdp, rng, order)
        parameters = random_parameters(mdp, rng, gap) if gap else None
        agent = student.new("SoftmaxPolicy", **settings)
        if parameters is not None:
            agent.call("set_parameters", parameters, returns=ANYTHING)
        weight = parameters["policy.weight"] if parameters else [[0.0] * len(mdp.states())] * 2
        shown = f"SoftmaxPolicy({describe_settings(settings)}) with " + (
            "all parameters zero" if parameters is None else f"policy.weight={weight}"
        )
        states = [s for s in mdp.states() if not mdp.is_end(s)]
        probabilities_got = agent.calls("action_probabilities", [(s,) for s in states], returns=PROBABILITIES)
        for state, got in zip(states, probabilities_got, strict=True):
            check_probabilities(mdp, order, weight, state, got, shown)
        for state, probabilities_state in zip(states, probabilities_got, strict=True):
            check_frequencies(agent, mdp, state, probabilities_state, shown)
    settings = agent_settings(MDP, rng)
    expect_same_seed_alike(
        student, "SoftmaxPolicy", settings, "get_action", [(1,)] * SAME_SEED_CALLS, returns=valid_action(MDP.actions(1))
    )


def check_probabilities(mdp: FlakyTramMDP, order, weight, state, got: dict, shown: str) -> None:
    """The agent's action_probabilities(state) against the softmax of its valid actions' logits."""
    valid = mdp.actions(state)
    column = mdp.states().index(state)
    want = dict(zip(valid, softmax([weight[list(order).index(a)][column] for a in valid])))
    expect(
        set(got) == set(valid),
        (
            f"{shown}, pi({state}) gave probabilities for {sorted(got)}; it must give one per valid action {valid}, in "
            "the order of self.actions(state)"
        ),
    )
    for action in valid:
        expect(
            close(got[action], want[action], TORCH_TOLERANCE),
            (
                f"{shown}, pi({state}) gives {action!r} the probability {float(got[action]):.6g}; the softmax of the "
                "valid "
                f"actions' logits gives {want[action]:.6g} (the logit of action a is row all_actions.index(a) of theta)"
            ),
        )


def check_frequencies(agent: Agent, mdp: FlakyTramMDP, state, probabilities_state: dict, shown: str) -> None:
    """get_action(state) chooses each valid action as often as the agent's own pi says."""
    valid = mdp.actions(state)
    calls = CALLS_PER_STATE if len(valid) > 1 else 30
    chosen = agent.calls("get_action", [(state,)] * calls, returns=valid_action(valid))
    for action in valid:
        p = float(probabilities_state[action])
        expect_frequency(
            chosen,
            calls,
            action,
            p,
            lambda count, lo, hi: (
                f"{shown}, get_action({state}) chose {action!r} {count} times in {calls} calls; your pi({state}) "
                "gives it "
                f"the probability {p:.4f}, so between {lo} and {hi} times is expected: sample from pi, do not take the "
                "most likely action"
            ),
        )


def softmax(logits: list[float]) -> list[float]:
    top = max(logits)
    exps = [math.exp(z - top) for z in logits]
    return [e / sum(exps) for e in exps]


# --- reinforce_baseline and actor_critic: scripted rollouts against the reference ------

# The three scripts of a part: (tram, order of all_actions). Every grading has a flipped
# order and a tram of another size, whatever its seed.
SCRIPTED_CASES = ((MDP, ACTION_ORDERS[0]), (MDP, ACTION_ORDERS[1]), (LARGER_MDP, ACTION_ORDERS[0]))


def parameters_along(agent: Agent, mdp: FlakyTramMDP, script: list[tuple]) -> list[dict]:
    """The agent's parameters after each step of `script` (one round trip for the lot)."""
    requests = []
    for step in script:
        requests += [
            agent.request("incorporate_feedback", *step, returns=ANYTHING),
            agent.request("get_parameters", returns=parameters_shape(mdp)),
        ]
    answers = agent.session.batch(requests)
    return [flat_parameters(values) for values in answers[1::2]]


def script_for(mdp: FlakyTramMDP, rng: random.Random) -> list[tuple]:
    """Three scripted rollouts (tram failures included). On a tram other than the
    notebook's they visit a state where its actions differ from the notebook's mdp
    (state 4 by tram, or states 6 and 7), so an agent that reads that mdp shows."""
    while True:
        script = [step for _ in range(3) for step in scripted_rollout(mdp, rng, allow_repeats=True)]
        if mdp.num_locs == MDP.num_locs or any(s >= MDP.num_locs or (s, a) == (4, "tram") for s, a, *_ in script):
            return script


def check_against_reference(class_name: str):
    """A part that feeds the same scripted rollouts, from the same random initial
    parameters, to the student's and the reference's `class_name`, and compares every
    parameter after every step."""

    def check(student: Session, reference: Session, rng: random.Random) -> None:
        for mdp, order in SCRIPTED_CASES:
            settings = agent_settings(mdp, rng, order)
            parameters = random_parameters(mdp, rng)
            script = script_for(mdp, rng)
            context = f"{class_name}({describe_settings(settings)})"

            def expected_parameters():
                agent = reference.new(class_name, **settings)
                agent.call("set_parameters", parameters, returns=ANYTHING)
                return parameters_along(agent, mdp, script)

            key = (class_name, describe_settings(settings), repr(parameters), tuple(script))
            expected = reference.memo(key, expected_parameters)
            mine = student.new(class_name, **settings)
            mine.call("set_parameters", parameters, returns=ANYTHING)
            seen = parameters_along(mine, mdp, script)
            for index, (step, got) in enumerate(zip(script, seen, strict=True)):
                wrong = next(
                    (name for name in expected[index] if not close(got[name], expected[index][name], TORCH_TOLERANCE)),
                    None,
                )
                if wrong is not None:
                    before = expected[index - 1][wrong] if index else None
                    was = f" (it was {before:.6g} before this step)" if before is not None else ""
                    raise Failed(
                        f"{context}, starting from the parameters {parameters}: after the feedback\n  "
                        + "\n  ".join(describe_step(s) for s in script[max(0, index - 7) : index + 1])
                        + f"\nyour {describe_parameter(wrong, settings)} is {got[wrong]:.6g}, but it should be "
                        f"{expected[index][wrong]:.6g}{was}."
                    )

    return check


PARTS = {
    "estimators": Part(check_estimators, needs=("true_mean", "single_sample", "two_sample_mean", "noisy_sample")),
    "control_variate": Part(check_control_variate, needs=("control_variate_sample",)),
    "softmax_policy": Part(check_softmax_policy, needs=("SoftmaxPolicy",)),
    "reinforce_baseline": Part(check_against_reference("ReinforceWithBaseline"), needs=("ReinforceWithBaseline",)),
    "actor_critic": Part(check_against_reference("ActorCritic"), needs=("ActorCritic",)),
    "learning": Part(check_learning, needs=("ReinforceWithBaseline", "ActorCritic"), seconds=180.0),
}
