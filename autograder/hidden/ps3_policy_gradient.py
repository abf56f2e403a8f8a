"""Hidden tests of ps3_policy_gradient: REINFORCE with a linear softmax policy.

Every part judges behaviour, never one implementation:
- `policy`: pi(state) against the softmax over the valid actions of logits the test
  writes into the agent (one entry per valid action, summing to one);
- `sampling`: get_action's frequencies against the agent's own pi (or the softmax
  policy, where that pi is degenerate), only valid actions, on a tram the notebook does
  not have; two agents built with the same seed choose alike;
- `feedback`: the parameters after every step of scripted rollouts, from a fixed
  initialisation, against the reference agent fed the same script, on trams of three sizes;
- `learning`: the agent in two towns that only their fares tell apart (ps3_learning).
"""

from __future__ import annotations

import math
import random

from rlcourse import FlakyTramMDP

from ..replies import ANYTHING, FINITE_NUMBER, canonical, matrix_of, valid_action
from ..session import Agent, Session
from . import ps3_learning as learning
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

MDP = FlakyTramMDP(num_locs=6, failure_prob=0.1)
LARGER_MDP = FlakyTramMDP(num_locs=8, failure_prob=0.1)
ACTION_ORDERS = (("walk", "tram"), ("tram", "walk"))

# The agent's parameters are float32 and its arithmetic is not the reference's (other
# loops, log_softmax or log of softmax, another order of summation): agreement to 1e-5,
# relative to the size of the number, is what two correct agents reach. The smallest
# difference a tested bug makes is far larger (see the mutants in the tests).
FLOAT32_TOLERANCE = 1e-5


def settings_for(mdp: FlakyTramMDP, rng: random.Random, **fixed) -> dict:
    settings = dict(
        actions=tram_action_table(mdp),
        states=mdp.states(),
        all_actions=list(rng.choice(ACTION_ORDERS)),
        discount=rng.choice([0.5, 0.8, 0.9, 1.0]),
        learning_rate=rng.choice([0.05, 0.1, 0.2]),
        seed=rng.randrange(2**31),
    )
    settings.update(fixed)
    return settings


def describe_settings(settings: dict) -> str:
    shown = ", ".join(f"{k}={settings[k]}" for k in ("all_actions", "discount", "learning_rate") if k in settings)
    return f"Reinforce({shown}) on a tram with {len(settings['states'])} locations"


def random_weights(mdp: FlakyTramMDP, all_actions, rng: random.Random, *, spread: float) -> list[list[float]]:
    """Logits for every (action, state): valid pairs uniform in [-spread, spread], and a large
    logit for the tram where it is not valid (a policy that does not mask it shows)."""
    weight = []
    for action in all_actions:
        row = []
        for state in mdp.states():
            valid = not mdp.is_end(state) and action in mdp.actions(state)
            row.append(round(rng.uniform(-spread, spread), 3) if valid else round(rng.uniform(3.0, 5.0), 3))
        weight.append(row)
    return weight


def softmax_policy(mdp: FlakyTramMDP, all_actions, weight, state) -> list[float]:
    """pi_theta(. | state) over the valid actions, in the order of mdp.actions(state)."""
    column = mdp.states().index(state)
    logits = [weight[list(all_actions).index(a)][column] for a in mdp.actions(state)]
    top = max(logits)
    exps = [math.exp(x - top) for x in logits]
    return [e / sum(exps) for e in exps]


def as_probabilities(value, state, valid) -> list[float]:
    """What pi(state) returned, as a list of floats, or Failed saying what is wrong with it."""
    try:
        items = value.tolist() if hasattr(value, "tolist") else list(value)
        if not isinstance(items, list):  # a 0-d array: one number, not a 1-D tensor
            raise TypeError
    except TypeError:
        raise Failed(
            f"pi({state}) returned {value!r}; it should return a 1-D tensor of probabilities, "
            f"one per valid action {valid}"
        ) from None
    if any(isinstance(x, list) for x in items) or not all(
        isinstance(x, (int, float)) and not isinstance(x, bool) for x in items
    ):
        raise Failed(
            f"pi({state}) returned {items!r}; it should return a 1-D tensor of probabilities, "
            f"one per valid action {valid}"
        )
    if len(items) != len(valid):
        raise Failed(
            f"pi({state}) has {len(items)} entries, {items}, but the valid actions in state {state} "
            f"are {valid}: return one probability per valid action, in the order of "
            "self.actions(state), and give the invalid ones none"
        )
    if not all(math.isfinite(x) for x in items):
        raise Failed(f"pi({state}) = {items} is not finite")
    return [float(x) for x in items]


def nonend_states(mdp: FlakyTramMDP) -> list[int]:
    return [s for s in mdp.states() if not mdp.is_end(s)]


# --- policy ---------------------------------------------------------------------


def check_policy(student: Session, reference: Session, rng: random.Random) -> None:
    """pi(s) is the softmax of the logits theta[., s] over the valid actions only, aligned
    with actions(s), and it sums to one; at theta = 0 it is uniform."""
    cases = [(MDP, None), (MDP, 2.0), (LARGER_MDP, 2.0), (MDP, 4.0)]
    for index, (mdp, spread) in enumerate(cases):
        settings = settings_for(mdp, rng, all_actions=list(ACTION_ORDERS[index % 2]))
        agent = student.new("Reinforce", **settings)
        if spread is None:
            weight = [[0.0] * len(mdp.states()) for _ in settings["all_actions"]]
            what = "theta = 0 (as built)"
        else:
            weight = random_weights(mdp, settings["all_actions"], rng, spread=spread)
            agent.call("set_parameters", weight, returns=ANYTHING)
            what = "theta set to " + describe_weights(mdp, settings["all_actions"], weight)
        states = nonend_states(mdp)
        # Any reply is taken here: what is wrong with one that is not a distribution over the
        # valid actions is the part's to say (as_probabilities), and it says more.
        returned = agent.calls("pi", [(s,) for s in states], returns=ANYTHING)
        for state, value in zip(states, returned, strict=True):
            valid = mdp.actions(state)
            got = as_probabilities(value, state, valid)
            want = softmax_policy(mdp, settings["all_actions"], weight, state)
            total = sum(got)
            problem = f"sums to {total:.6g}" if abs(total - 1.0) > FLOAT32_TOLERANCE else "has a negative entry"
            expect(
                abs(total - 1.0) <= FLOAT32_TOLERANCE and min(got) >= -FLOAT32_TOLERANCE,
                (
                    f"{describe_settings(settings)} with {what}: pi({state}) = {fmt(got)} {problem}; "
                    f"it should be a probability distribution over the valid actions {valid}, here {fmt(want)}"
                ),
            )
            expect(
                all(abs(g - w) <= FLOAT32_TOLERANCE for g, w in zip(got, want)),
                (
                    f"{describe_settings(settings)} with {what}: pi({state}) = {fmt(got)}, but the softmax of the "
                    f"logits of the valid actions {valid} (in that order) is {fmt(want)}"
                ),
            )


def describe_weights(mdp, all_actions, weight) -> str:
    parts = [
        f"theta[{a}, {s}] = {row[j]:g}"
        for a, row in zip(all_actions, weight)
        for j, s in enumerate(mdp.states())
        if not mdp.is_end(s)
    ]
    return ", ".join(parts)


def fmt(values) -> str:
    return "[" + ", ".join(f"{v:.6g}" for v in values) + "]"


# --- sampling -------------------------------------------------------------------

# Sampling runs on a tram of another size than the notebook's (8 locations: the tram is
# valid in state 4, and states 6 and 7 exist), so an agent that reads the notebook's `mdp`
# instead of self.actions shows.
SAMPLING_MDP = LARGER_MDP
# Calls of get_action per state with two valid actions, and per state with one (only
# validity is checked there).
CALLS_PER_STATE = 800
CALLS_PER_FORCED_STATE = 100
# The written logits give the first valid action a probability in [0.2, 0.3] or [0.7,
# 0.8] (a logit difference d with |d| in [0.85, 1.39]): far from 1/2, so sampling that
# pairs the probabilities with the wrong actions, or ignores them, shows; far from 0 and 1,
# so always taking the likelier action shows. Miss rates (exact binomial sums, computed with
# binomial_bounds at the check's false alarm of 1e-8 per count, at the worst p of the
# range, p = 0.7): for one state of 800 calls, an agent that samples uniformly passes with
# probability 1.6e-9, one that swaps the probabilities (p for 1 - p) 5e-71, and one that
# always takes the likelier action 0 (800 of 800 is outside the bounds of p <= 0.9). A
# grading checks 8 such states (4 states, 2 orders of all_actions), all of which a bug
# must pass.
LOGIT_GAPS = (0.85, 1.39)
# The agent's own pi is the yardstick only when it is a distribution over the valid
# actions whose every entry is at least this (so a frequency check against it has power:
# an agent that always takes one action gets 800 of 800 calls, outside the bounds of any
# p <= 0.9); else the softmax policy of the written logits is (so an agent whose pi is
# one-hot on the action it always takes is judged against the spec's policy).
MIN_OWN_PROBABILITY = 0.1
# Calls for the own-generator rule: theta = 0, so each of these choices is a fair coin in
# states 1 to 3, and two agents that draw independent streams (a generator they share)
# agree on all of them with probability 2^-48 = 3.6e-15 (the miss rate); a correct agent
# never fails (no false alarm).
SAME_SEED_CALLS = [(state,) for state in (1, 2, 3) for _ in range(16)]


def sampling_weights(mdp: FlakyTramMDP, all_actions, rng: random.Random) -> list[list[float]]:
    """Logits with a gap of LOGIT_GAPS between the two valid actions of each state (either
    sign), and a large logit for the tram where it is not valid."""
    weight = random_weights(mdp, all_actions, rng, spread=1.0)
    for column, state in enumerate(mdp.states()):
        if not mdp.is_end(state) and len(mdp.actions(state)) == 2:
            gap = rng.uniform(*LOGIT_GAPS) * rng.choice((-1.0, 1.0))
            weight[0][column] = round(gap / 2, 3)
            weight[1][column] = round(-gap / 2, 3)
    return weight


def choices_of(agent: Agent, state, valid, calls: int) -> list[str]:
    """`calls` answers of get_action(state), each a valid action (a numpy str holding one
    is one), as the grader spells them; any other answer is the part's error."""
    answers = agent.calls("get_action", [(state,)] * calls, returns=valid_action(valid))
    return [canonical(a, valid) for a in answers]


def check_sampling(student: Session, reference: Session, rng: random.Random) -> None:
    """get_action(s) returns valid actions only, each as often as pi(s) says (checked
    against the agent's own pi when that is a distribution over the valid actions that
    gives each at least MIN_OWN_PROBABILITY, else against the softmax policy), on a tram
    of another size than the notebook's; two agents built with the same seed choose alike."""
    mdp = SAMPLING_MDP
    for order in ACTION_ORDERS:
        settings = settings_for(mdp, rng, all_actions=list(order))
        agent = student.new("Reinforce", **settings)
        weight = sampling_weights(mdp, order, rng)
        agent.call("set_parameters", weight, returns=ANYTHING)
        for state in nonend_states(mdp):
            valid = mdp.actions(state)
            calls = CALLS_PER_STATE if len(valid) > 1 else CALLS_PER_FORCED_STATE
            chosen = choices_of(agent, state, valid, calls)
            if len(valid) < 2:
                continue
            own = own_policy(agent, state, valid)
            probabilities = own or softmax_policy(mdp, order, weight, state)
            whose = (
                ""
                if own
                else (
                    f" (the softmax of its logits: your pi({state}) does not give each valid action "
                    f"at least {MIN_OWN_PROBABILITY})"
                )
            )
            for action, p in zip(valid, probabilities):
                expect_frequency(
                    chosen,
                    calls,
                    action,
                    p,
                    lambda count, lo, hi: (
                        f"{describe_settings(settings)} with theta set so that pi({state}) = "
                        f"{fmt(probabilities)}{whose} over {valid}: get_action({state}) chose {action!r} {count} "
                        "times in "
                        f"{CALLS_PER_STATE} calls; sampling from pi chooses it with probability {p:.4g}, so between "
                        f"{lo} and {hi} times is expected"
                    ),
                )
    # States 1 to 3 have both actions on every tram of 6 locations or more.
    expect_same_seed_alike(
        student,
        "Reinforce",
        settings_for(mdp, rng),
        "get_action",
        SAME_SEED_CALLS,
        returns=valid_action([FlakyTramMDP.WALK, FlakyTramMDP.TRAM]),
    )


def own_policy(agent: Agent, state, valid) -> list[float] | None:
    """The agent's pi(state) if it is a probability distribution over the valid actions
    that gives each of them at least MIN_OWN_PROBABILITY."""
    try:
        probabilities = as_probabilities(agent.call("pi", state, returns=ANYTHING), state, valid)
    except Failed:
        return None
    if abs(sum(probabilities) - 1.0) > FLOAT32_TOLERANCE or min(probabilities) < MIN_OWN_PROBABILITY:
        return None
    return probabilities


# --- feedback: scripted rollouts against the reference -----------------------------


def utility_of(rollout: list[tuple], discount: float) -> float:
    return sum(discount**t * step[2] for t, step in enumerate(rollout))


# The trams of the scripts: the notebook's, and two of other sizes (every rollout of
# those visits a state the notebook's tram does not have, or takes the tram in state 4,
# where the notebook's has none), so an agent that reads the notebook's `mdp` shows.
FEEDBACK_MDPS = (MDP, LARGER_MDP, FlakyTramMDP(num_locs=7, failure_prob=0.1))


def feedback_script(mdp: FlakyTramMDP, rng: random.Random, discount: float) -> list[list[tuple]]:
    """Three rollouts of `mdp` with random actions and rewards. Each has a utility far
    from 0, and at least one visits a state twice (a tram failure): with one-hot features
    a step per transition only differs from one step per rollout when a state repeats."""
    while True:
        rollouts = [scripted_rollout(mdp, rng, allow_repeats=True) for _ in range(3)]
        if any(abs(utility_of(r, discount)) < 1.0 for r in rollouts):
            continue
        if any(len({step[0] for step in r}) < len(r) for r in rollouts):
            return rollouts


def parameters_along(agent: Agent, weight, steps: list[tuple]) -> list:
    """The agent's parameters after each step, from `weight`, in one round trip: one
    matrix per step, of theta's shape."""
    shape = matrix_of(len(weight), len(weight[0]), FINITE_NUMBER)
    requests = [agent.request("set_parameters", weight, returns=ANYTHING)]
    for step in steps:
        requests += [
            agent.request("incorporate_feedback", *step, returns=ANYTHING),
            agent.request("get_parameters", returns=shape),
        ]
    return agent.session.batch(requests)[2::2]


def as_matrix(value, rows: int, columns: int) -> list[list[float]] | None:
    try:
        matrix = value.tolist() if hasattr(value, "tolist") else [list(row) for row in value]
        if len(matrix) == rows and all(len(row) == columns for row in matrix):
            return [[float(x) for x in row] for row in matrix]
    except (TypeError, ValueError):
        pass
    return None


def check_feedback(student: Session, reference: Session, rng: random.Random) -> None:
    """theta does not move during a rollout; at its end it takes one SGD step on
    -U sum_t log pi(a_t | s_t), with U the discounted utility of that rollout alone."""
    for k, mdp in enumerate(FEEDBACK_MDPS):
        # Discounts other than 1 (a missing or shifted discount shows), and 1 once.
        settings = settings_for(mdp, rng, discount=1.0 if k == 1 else rng.choice([0.5, 0.8, 0.9]))
        order = settings["all_actions"]
        weight = [[round(rng.uniform(-1.0, 1.0), 3) for _ in mdp.states()] for _ in order]
        rollouts = feedback_script(mdp, rng, settings["discount"])
        steps = [step for rollout in rollouts for step in rollout]
        key = ("feedback", describe_settings(settings), settings["seed"], str(weight), tuple(steps))
        expected = reference.memo(key, lambda: parameters_along(reference.new("Reinforce", **settings), weight, steps))
        got = parameters_along(student.new("Reinforce", **settings), weight, steps)
        ends = [sum(len(r) for r in rollouts[: k + 1]) - 1 for k in range(len(rollouts))]
        for index, (mine, want) in enumerate(zip(got, expected, strict=True)):
            matrix = as_matrix(mine, len(order), len(mdp.states()))
            if matrix is None:
                raise Failed(
                    f"get_parameters() returned {mine!r}; theta should keep its shape "
                    f"({len(order)}, {len(mdp.states())})"
                )
            for i, action in enumerate(order):
                for j, state in enumerate(mdp.states()):
                    if close(matrix[i][j], want[i][j], FLOAT32_TOLERANCE):
                        continue
                    number = next(k for k, end in enumerate(ends) if index <= end)
                    first = ends[number - 1] + 1 if number else 0
                    shown = steps[first : index + 1]
                    mid = index not in ends
                    before = weight if index == 0 else as_matrix(expected[index - 1], len(order), len(mdp.states()))
                    raise Failed(
                        f"{describe_settings(settings)}, with theta set to "
                        + describe_weights(mdp, order, weight)
                        + (f", then {number} rollout(s) of feedback" if number else "")
                        + ": after the feedback\n  "
                        + "\n  ".join(describe_step(s) for s in shown)
                        + f"\nyour theta[{action}, {state}] is {matrix[i][j]:.6g}, but it should be "
                        f"{want[i][j]:.6g} (it was {before[i][j]:.6g} before this step)."
                        + (" The rollout has not ended: theta should not move yet." if mid else "")
                    )


# --- learning in two towns (see ps3_learning) ----------------------------------------

REFERENCE_HELPERS = learning.REFERENCE_HELPERS  # the reference's learning runs, inside its worker


def check_learning(student: Session, reference: Session, rng: random.Random) -> None:
    """In two towns that only their fares tell apart, the agent earns about what the
    reference earns, and its pi(1) favours each town's own pi*(1)."""
    learning.check_learning(student, reference, rng, as_probabilities)


PARTS = {
    "policy": Part(check_policy, needs=("Reinforce",)),
    "sampling": Part(check_sampling, needs=("Reinforce",)),
    "feedback": Part(check_feedback, needs=("Reinforce",)),
    "learning": Part(check_learning, needs=("Reinforce",), seconds=120.0),
}
