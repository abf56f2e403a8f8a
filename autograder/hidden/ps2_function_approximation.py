"""Hidden tests of ps2_function_approximation: Q-learning with a linear Q_theta, in torch.

Q_theta is linear in one-hot features of (state, action).

Every part judges behaviour, never one implementation:
- `epsilon_greedy`: the greedy policy `pi` and the frequencies of `get_action` against
  the epsilon-greedy probabilities, from parameters the test writes into the agent, and
  two agents built with the same seed choosing alike;
- `update`: the parameters after every step of scripted rollouts, against the
  semi-gradient SGD step worked out here from the parameters before the step (from the
  constructor's initialisation, which must be the reference's, and from parameters the
  test writes), and the Q-values at the end;
- `learning` (ps2_learning.py): the agent in two towns with the same states and actions
  but other fares, against the reference agent, and its greedy action against each
  town's pi* where the towns' pi* differ.

The first two parts build their agents for a town with more locations than the
notebook's `mdp` (ps2_model.py), so an agent that reads that MDP shows it. The agent's
parameters travel through the locked accessors `get_parameters` and `set_parameters`,
its Q-values through the locked `q_value`. An action may come back as any str (a numpy
str too) that holds a valid action's name.
"""

from __future__ import annotations

import random

from rlcourse import FlakyTramMDP

from ..replies import ANYTHING, FINITE_NUMBER, valid_action
from ..session import Agent, Session
from . import ps2_learning as learning
from .common import (
    Failed,
    Part,
    close,
    describe_step,
    expect,
    expect_frequency,
    expect_same_seed_alike,
    scripted_rollout,
    state_action_pairs,
    tram_action_table,
)
from .ps2_model import (
    ACTION_NAMES,
    AN_ACTION,
    FLOAT32_TOLERANCE,
    describe_pair,
    expected_step,
    feature_index,
    is_decisive,
    num_features,
    parameters,
    parameters_reply,
    q_of,
    random_parameters,
    same_parameters,
    town,
)


def read_parameters(agent: Agent, mdp: FlakyTramMDP) -> tuple[list[float], float]:
    return parameters(agent.call("get_parameters", returns=parameters_reply(mdp)))


def agent_settings(mdp: FlakyTramMDP, rng: random.Random, **fixed) -> dict:
    """Constructor arguments for `mdp`: a discount that is not 1 (so a missing discount
    shows), a learning rate away from 1, a seed from the part's generator."""
    settings = dict(
        actions=tram_action_table(mdp),
        num_states=len(mdp.states()),
        discount=rng.choice([0.5, 0.8, 0.9]),
        epsilon=0.4,
        learning_rate=rng.choice([0.1, 0.2, 0.3]),
        seed=rng.randrange(2**31),
    )
    settings.update(fixed)
    return settings


def describe_settings(settings: dict) -> str:
    return ", ".join(
        f"{k}={v}" for k, v in settings.items() if k in ("num_states", "discount", "epsilon", "learning_rate")
    )


# --- epsilon_greedy -------------------------------------------------------------

# Each frequency check fails a correct agent with probability at most 1e-8 (exact binomial
# tails, common.binomial_bounds); at most 20 of them can (two actions at up to 5 states,
# with epsilon 1 and 0.4; with epsilon 0, or one valid action, every call has one right
# answer), 2e-7 in all.
# Its power, from the same exact tails, against the nearest plausible bugs (a town has at
# least 4 states with two valid actions, each checked on 1000 calls):
# - exploring with probability 1 - epsilon: at epsilon 0 it chooses the greedy action half
#   the time, where every call must choose it (miss 2^-1000);
# - exploring among the other actions only: at epsilon 1 it never chooses the greedy one,
#   where 410 to 590 of 1000 are expected (miss 0); at epsilon 0.4 it chooses it with
#   probability 0.6, where 725 to 869 are expected (miss 1e-16 per state);
# - exploring with probability epsilon^2: 0.92 at epsilon 0.4 (miss 2.5e-8 per state,
#   below 1e-30 over 4 states);
# - exploring among every action: an invalid action at a state with one valid action,
#   with probability 0.2 per call at epsilon 0.4 (miss 0.8^100 = 2e-10 per state).
FREQUENCY_CALLS = 1000
ONE_ACTION_CALLS = 100
# Two agents with the same seed and epsilon 0.5 answer this many get_action calls at
# states with two valid actions. A correct agent never fails (its answers are a function
# of its seed). An agent that draws its exploring coin or its random action (or both) from
# a generator the agents share answers each call like an independent agent, and two
# independent answers agree with probability at most 0.75 (the coin differs with
# probability 1/2, and then a random action is the greedy one with probability 1/2): the
# miss rate is at most 0.75^100 = 3e-13. (Measured on 20000 simulated pairs of such agents:
# the calls agreed at a rate of 0.64 with the coin shared, 0.75 with the action shared,
# 0.63 with both; no pair agreed on all 100.)
SAME_SEED_CALLS = 100


def check_epsilon_greedy(student: Session, reference: Session, rng: random.Random) -> None:
    """pi is the greedy valid action; get_action takes a uniformly random valid action
    with probability epsilon, else pi's; neither changes the parameters; two agents built
    with the same seed choose alike."""
    mdp = town(rng)
    non_end = [s for s in mdp.states() if not mdp.is_end(s)]
    for epsilon in (0.0, 1.0, 0.4):
        settings = agent_settings(mdp, rng, epsilon=epsilon)
        agent = student.new("EpsilonGreedyQ", **settings)
        weight, bias = random_parameters(mdp, rng)
        agent.call("set_parameters", weight, bias, returns=ANYTHING)
        q = {pair: q_of(weight, bias, *pair) for pair in state_action_pairs(mdp)}

        def shown(state):
            return ", ".join(f"Q({state}, {a!r})={q[(state, a)]:.4g}" for a in mdp.actions(state))

        about = f"In a town of {len(mdp.states())} locations (num_states={len(mdp.states())}), with {{}}"
        greedy = {s: max(mdp.actions(s), key=lambda a: q[(s, a)]) for s in non_end}
        chosen = agent.calls("pi", [(s,) for s in non_end], returns=AN_ACTION)
        for state, action in zip(non_end, chosen, strict=True):
            expect(
                action == greedy[state],
                about.format(shown(state))
                + (
                    f", pi({state}) returned {action!r}; it should return the valid action with the highest Q, "
                    f"{greedy[state]!r} (the valid actions are self.actions({state}) = {mdp.actions(state)})"
                ),
            )
        for state in non_end:
            valid = mdp.actions(state)
            asked = FREQUENCY_CALLS if len(valid) > 1 else ONE_ACTION_CALLS
            chosen = agent.calls("get_action", [(state,)] * asked, returns=valid_action(valid))
            for action in valid:
                p = epsilon / len(valid) + (1 - epsilon if action == greedy[state] else 0.0)
                expect_frequency(
                    chosen,
                    asked,
                    action,
                    p,
                    lambda count, lo, hi: (
                        about.format(f"epsilon={epsilon} and {shown(state)}")
                        + (
                            f", get_action({state}) chose {action!r} {count} times in {asked} calls; epsilon-greedy "
                            f"chooses it with probability {p:g}, so between {lo} and {hi} times is expected"
                        )
                    ),
                )
        expect(
            same_parameters(read_parameters(agent, mdp), (weight, bias)),
            "calling pi and get_action changed the parameters; choosing an action must not train the model",
        )
    two_actions = [s for s in non_end if len(mdp.actions(s)) > 1]
    weight, bias = random_parameters(mdp, rng)
    expect_same_seed_alike(
        student,
        "EpsilonGreedyQ",
        agent_settings(mdp, rng, epsilon=0.5),
        "get_action",
        [(two_actions[i % len(two_actions)],) for i in range(SAME_SEED_CALLS)],
        valid_action(ACTION_NAMES),
        prepare=lambda agent: agent.call("set_parameters", weight, bias, returns=ANYTHING),
    )


# --- update: the semi-gradient step, worked out from the parameters before it ----------

# The scripted rollouts of each round go on until this many of their steps are decisive
# (ps2_model.is_decisive): a target from any next action but the greedy one differs there.
# A Q-learner that bootstraps from a next action drawn epsilon-greedily (the nearest
# plausible bug) agrees with the correct step until its first decisive step that draws
# the other action; with epsilon 1 each decisive step draws it with probability 1/2, so
# each of the two rounds with epsilon 1 misses it with probability 2^-30 = 9.3e-10 (both:
# 9e-19). Every other check here is exact arithmetic: a correct agent fails none.
DECISIVE_STEPS = 30


def diagnose(before, got, want, step, target, mdp) -> str:
    """What the step did differently, in terms of behaviour."""
    (w0, b0), (w1, b1), (w2, b2) = before, got, want
    state, action, reward, next_state, is_end = step
    own = feature_index(state, action)
    moved = [i for i in range(num_features(mdp)) if i != own and not close(w1[i], w0[i], FLOAT32_TOLERANCE)]
    lines = []
    for i in [own] + moved:
        if not close(w1[i], w2[i], FLOAT32_TOLERANCE):
            lines.append(
                f"the weight of {describe_pair(i)} became {w1[i]:.6g}, but it should be {w2[i]:.6g} "
                f"(it was {w0[i]:.6g})"
            )
    if not close(b1, b2, FLOAT32_TOLERANCE):
        lines.append(f"the bias became {b1:.6g}, but it should be {b2:.6g} (it was {b0:.6g})")
    bootstrap = (
        ""
        if is_end
        else (
            f"; the maximum is over self.actions({next_state}) = {mdp.actions(next_state)}, of this town of "
            f"{len(mdp.states())} locations"
        )
    )
    hint = (
        f"The target is {target:.6g}"
        + (" (the reward: the rollout ended)" if is_end else bootstrap)
        + f" and Q({state}, {action!r}) was {q_of(w0, b0, state, action):.6g}; one step on "
        "0.5 * (Q - target)^2 moves only the weight of (state, action) and the bias, each by "
        "-learning_rate * (Q - target)."
    )
    if moved and not is_end:
        hint += (
            " Your step also moved the weight of "
            + ", ".join(describe_pair(i) for i in moved)
            + ": the target must be a constant (no gradient through the next state's Q)."
        )
    return "; ".join(lines) + ". " + hint


def decisive_script(mdp: FlakyTramMDP, rng: random.Random, start: tuple, gamma: float, eta: float) -> list[tuple]:
    """Scripted rollouts (a pair may repeat: the tram fails), added until DECISIVE_STEPS of
    their steps are decisive for the parameters a correct agent has before each."""
    script, (weight, bias), decisive = [], start, 0
    while decisive < DECISIVE_STEPS:
        for step in scripted_rollout(mdp, rng, allow_repeats=True):
            decisive += is_decisive(weight, bias, step, gamma, eta, mdp)
            weight, bias, _ = expected_step(weight, bias, step, gamma, eta, mdp)
            script.append(step)
    return script


def check_update(student: Session, reference: Session, rng: random.Random) -> None:
    """After every step of scripted rollouts the parameters are those of one SGD step on
    0.5 (Q_theta(s, a) - target)^2 with target r + gamma max_a' Q_theta(s', a') over the
    valid a' (r at the end), computed from the parameters before the step."""
    mdp = town(rng)
    reply = parameters_reply(mdp)
    for epsilon, from_constructor in [(1.0, True), (0.4, False), (1.0, False)]:
        settings = agent_settings(mdp, rng, epsilon=epsilon)
        gamma, eta = settings["discount"], settings["learning_rate"]
        agent = student.new("ParameterizedQLearning", **settings)
        if from_constructor:
            before = read_parameters(agent, mdp)
            theirs = reference.memo(
                ("initial", len(mdp.states()), settings["seed"]),
                lambda: read_parameters(reference.new("ParameterizedQLearning", **settings), mdp),
            )
            expect(
                same_parameters(before, theirs),
                f"a new ParameterizedQLearning(num_states={len(mdp.states())}, seed={settings['seed']}) does not "
                "start from the parameters the locked constructor gives; do not replace or re-initialise "
                "self.model",
            )
        else:
            before = random_parameters(mdp, rng)
            agent.call("set_parameters", *before, returns=ANYTHING)
        script = decisive_script(mdp, rng, before, gamma, eta)
        requests = []
        for step in script:
            requests += [
                agent.request("incorporate_feedback", *step, returns=ANYTHING),
                agent.request("get_parameters", returns=reply),
            ]
        results = student.batch(requests)
        start = "the constructor's parameters" if from_constructor else "parameters set with set_parameters"
        for index, step in enumerate(script):
            got = parameters(results[2 * index + 1])
            want_weight, want_bias, target = expected_step(*before, step, gamma, eta, mdp)
            if not same_parameters(got, (want_weight, want_bias)):
                raise Failed(
                    f"ParameterizedQLearning({describe_settings(settings)}), starting from {start}: after the "
                    "feedback\n  "
                    + "\n  ".join(describe_step(s) for s in script[max(0, index - 5) : index + 1])
                    + "\n"
                    + diagnose(before, got, (want_weight, want_bias), step, target, mdp)
                )
            before = got
        pairs = state_action_pairs(mdp)
        values = agent.calls("q_value", pairs, returns=FINITE_NUMBER)
        for pair, value in zip(pairs, values, strict=True):
            want = q_of(*before, *pair)
            expect(
                close(value, want, FLOAT32_TOLERANCE),
                f"after the script, q_value{pair} returned {value!r}, but the model's parameters give {want:.6g}",
            )


PARTS = {
    "epsilon_greedy": Part(check_epsilon_greedy, needs=("EpsilonGreedyQ",)),
    "update": Part(check_update, needs=("ParameterizedQLearning",)),
    "learning": Part(learning.check_learning, needs=("ParameterizedQLearning",), seconds=60.0),
}
