"""Hidden tests of ps2_function_approximation: Q-learning with a linear Q_theta over
one-hot features, in torch.

Every part judges behaviour, never one implementation:
- `epsilon_greedy`: the greedy policy `pi` and the frequencies of `get_action` against
  the epsilon-greedy probabilities, from parameters the test writes into the agent;
- `update`: the parameters after every step of scripted rollouts, against the
  semi-gradient SGD step worked out here from the parameters before the step (from the
  constructor's initialisation, which must be the reference's, and from parameters the
  test writes), and the Q-values at the end;
- `learning`: the agent on the flaky tram, against the reference agent.

The agent's parameters travel through the locked accessors `get_parameters` and
`set_parameters`, its Q-values through the locked `q_value`.
"""

from __future__ import annotations

import random
import statistics

from rlcourse import FlakyTramMDP, simulate, value_iteration

from ..replies import ANYTHING, FINITE_NUMBER, Returns, list_of, one_of, record, valid_action
from ..session import Agent, RemoteAgent, Session
from .common import (
    Failed,
    Part,
    expect_frequency,
    close,
    describe_step,
    expect,
    scripted_rollout,
    state_action_pairs,
    tram_action_table,
)

MDP = FlakyTramMDP(num_locs=6, failure_prob=0.1)
ACTION_NAMES = ("walk", "tram")
# The pairs in the order of the features: (1, walk), (1, tram), (2, walk), ..., (6, tram).
FEATURE_PAIRS = [(s, a) for s in MDP.states() for a in ACTION_NAMES]
NUM_FEATURES = len(FEATURE_PAIRS)
VALID_PAIRS = state_action_pairs(MDP)
NON_END_STATES = [s for s in MDP.states() if not MDP.is_end(s)]

# The models are float32: a student's step and the one worked out here in float64 from the
# same parameters agree to about 1e-7 relative; 1e-5 leaves room for any order of operations.
FLOAT32_TOLERANCE = 1e-5


def feature_index(state, action) -> int:
    return (state - 1) * len(ACTION_NAMES) + ACTION_NAMES.index(action)


def describe_pair(index: int) -> str:
    state, action = FEATURE_PAIRS[index]
    return f"({state}, {action!r})"


# What the locked get_parameters returns.
PARAMETERS = Returns(
    f"{NUM_FEATURES} finite weights and a finite bias (did your code replace self.model, or make a parameter NaN "
    "or infinite?)",
    record({"weight": list_of(NUM_FEATURES, FINITE_NUMBER), "bias": FINITE_NUMBER}).accepts)
# pi(state) is an action's name; whether it is the right, valid one is the part's to judge.
AN_ACTION = one_of(ACTION_NAMES, f"an action, one of {list(ACTION_NAMES)}")


def parameters(value) -> tuple[list[float], float]:
    """(weight, bias) from what `get_parameters` returned (a reply PARAMETERS accepted)."""
    return [float(w) for w in value["weight"]], float(value["bias"])


def read_parameters(agent: Agent) -> tuple[list[float], float]:
    return parameters(agent.call("get_parameters", returns=PARAMETERS))


def q_of(weight: list[float], bias: float, state, action) -> float:
    """Q_theta(s, a) = w . phi(s, a) + b for one-hot phi."""
    return weight[feature_index(state, action)] + bias


def random_parameters(rng: random.Random) -> tuple[list[float], float]:
    """Weights that make no state's valid actions tie, and give every pair that is *not*
    valid (the tram at 4 and 5, both pairs of the end state 6) a weight larger than any
    valid one: an agent that looks at invalid actions, or past the end, then shows it."""
    weight = [0.0] * NUM_FEATURES
    for i, pair in enumerate(FEATURE_PAIRS):
        if pair in VALID_PAIRS:
            weight[i] = round(rng.uniform(-6.0, 0.0), 3) + 0.001 * i
        else:
            weight[i] = round(rng.uniform(2.0, 6.0), 3)
    return weight, round(rng.uniform(-1.0, 1.0), 3)


def agent_settings(rng: random.Random, **fixed) -> dict:
    """Constructor arguments: a discount that is not 1 (so a missing discount shows), a
    learning rate away from 1, a seed from the part's generator."""
    settings = dict(
        actions=tram_action_table(MDP),
        num_states=len(MDP.states()),
        discount=rng.choice([0.5, 0.8, 0.9]),
        epsilon=0.4,
        learning_rate=rng.choice([0.1, 0.2, 0.3]),
        seed=rng.randrange(2**31),
    )
    settings.update(fixed)
    return settings


def describe_settings(settings: dict) -> str:
    return ", ".join(f"{k}={v}" for k, v in settings.items() if k in ("discount", "epsilon", "learning_rate"))


# --- epsilon_greedy -------------------------------------------------------------


def check_epsilon_greedy(student: Session, reference: Session, rng: random.Random) -> None:
    """pi is the greedy valid action; get_action takes a uniformly random valid action
    with probability epsilon, else pi's; neither changes the parameters."""
    # Where two actions are valid each frequency is checked on 1000 calls; where only one
    # is, every call must return it, and 100 calls show an invalid choice well enough.
    for epsilon in (0.0, 1.0, 0.4):
        settings = agent_settings(rng, epsilon=epsilon)
        agent = student.new("EpsilonGreedyQ", **settings)
        weight, bias = random_parameters(rng)
        agent.call("set_parameters", weight, bias, returns=ANYTHING)
        q = {pair: q_of(weight, bias, *pair) for pair in VALID_PAIRS}
        shown = lambda state: ", ".join(f"Q({state}, {a!r})={q[(state, a)]:.4g}" for a in MDP.actions(state))
        greedy = {s: max(MDP.actions(s), key=lambda a: q[(s, a)]) for s in NON_END_STATES}
        chosen = agent.calls("pi", [(s,) for s in NON_END_STATES], returns=AN_ACTION)
        for state, action in zip(NON_END_STATES, chosen, strict=True):
            expect(action == greedy[state], (
                f"with {shown(state)}, pi({state}) returned {action!r}; it should return the valid action with the "
                f"highest Q, {greedy[state]!r}"
                + (" (the tram does not run there, whatever its weight)" if len(MDP.actions(state)) == 1 else "")
            ))
        for state in NON_END_STATES:
            valid = MDP.actions(state)
            calls_per_state = 1000 if len(valid) > 1 else 100
            chosen = agent.calls("get_action", [(state,)] * calls_per_state, returns=valid_action(valid))
            for action in valid:
                p = epsilon / len(valid) + (1 - epsilon if action == greedy[state] else 0.0)
                expect_frequency(chosen, calls_per_state, action, p, lambda count, lo, hi: (
                    f"with epsilon={epsilon} and {shown(state)}, get_action({state}) chose {action!r} {count} times in "
                    f"{calls_per_state} calls; epsilon-greedy chooses it with probability {p:g}, so between {lo} and "
                    f"{hi} times is expected"
                ))
        after_weight, after_bias = read_parameters(agent)
        expect(all(close(a, b, FLOAT32_TOLERANCE) for a, b in zip(after_weight + [after_bias], weight + [bias],
                                                                  strict=True)),
               "calling pi and get_action changed the parameters; choosing an action must not train the model")


# --- update: the semi-gradient step, worked out from the parameters before it ----------


def expected_step(weight: list[float], bias: float, step: tuple, gamma: float, eta: float):
    """The parameters after one SGD step on 0.5 (Q(s, a) - target)^2 with a constant target,
    and the target itself."""
    state, action, reward, next_state, is_end = step
    if is_end:
        target = reward
    else:
        target = reward + gamma * max(q_of(weight, bias, next_state, a) for a in MDP.actions(next_state))
    error = q_of(weight, bias, state, action) - target
    new_weight = list(weight)
    new_weight[feature_index(state, action)] -= eta * error
    return new_weight, bias - eta * error, target


def diagnose(before, got, want, step, target) -> str:
    """What the step did differently, in terms of behaviour."""
    (w0, b0), (w1, b1), (w2, b2) = before, got, want
    state, action, reward, next_state, is_end = step
    own = feature_index(state, action)
    moved = [i for i in range(NUM_FEATURES) if i != own and not close(w1[i], w0[i], FLOAT32_TOLERANCE)]
    lines = []
    for i in [own] + moved:
        if not close(w1[i], w2[i], FLOAT32_TOLERANCE):
            lines.append(f"the weight of {describe_pair(i)} became {w1[i]:.6g}, but it should be {w2[i]:.6g} "
                         f"(it was {w0[i]:.6g})")
    if not close(b1, b2, FLOAT32_TOLERANCE):
        lines.append(f"the bias became {b1:.6g}, but it should be {b2:.6g} (it was {b0:.6g})")
    hint = (f"The target is {target:.6g}" + (" (the reward: the rollout ended)" if is_end else "")
            + f" and Q({state}, {action!r}) was {q_of(w0, b0, state, action):.6g}; one step on "
            "0.5 * (Q - target)^2 moves only the weight of (state, action) and the bias, each by "
            "-learning_rate * (Q - target).")
    if moved and not is_end:
        hint += (" Your step also moved the weight of " + ", ".join(describe_pair(i) for i in moved)
                 + ": the target must be a constant (no gradient through the next state's Q).")
    return "; ".join(lines) + ". " + hint


def check_update(student: Session, reference: Session, rng: random.Random) -> None:
    """After every step of scripted rollouts the parameters are those of one SGD step on
    0.5 (Q_theta(s, a) - target)^2 with target r + gamma max_a' Q_theta(s', a') over the
    valid a' (r at the end), computed from the parameters before the step."""
    for round_number, (epsilon, from_constructor) in enumerate([(1.0, True), (0.4, False), (1.0, False)]):
        settings = agent_settings(rng, epsilon=epsilon)
        gamma, eta = settings["discount"], settings["learning_rate"]
        script = [step for _ in range(3) for step in scripted_rollout(MDP, rng, allow_repeats=True)]
        agent = student.new("ParameterizedQLearning", **settings)
        if from_constructor:
            mine = read_parameters(agent)
            theirs = reference.memo(("initial", settings["seed"]), lambda: read_parameters(
                reference.new("ParameterizedQLearning", **settings)))
            expect(all(close(a, b, FLOAT32_TOLERANCE) for a, b in zip(mine[0] + [mine[1]], theirs[0] + [theirs[1]])),
                   f"a new ParameterizedQLearning(seed={settings['seed']}) does not start from the parameters the "
                   "locked constructor gives; do not replace or re-initialise self.model")
            before = mine
        else:
            before = random_parameters(rng)
            agent.call("set_parameters", *before, returns=ANYTHING)
        requests = []
        for step in script:
            requests += [agent.request("incorporate_feedback", *step, returns=ANYTHING),
                         agent.request("get_parameters", returns=PARAMETERS)]
        results = student.batch(requests)
        start = "the constructor's parameters" if from_constructor else "parameters set with set_parameters"
        for index, step in enumerate(script):
            got = parameters(results[2 * index + 1])
            want_weight, want_bias, target = expected_step(*before, step, gamma, eta)
            if not all(close(a, b, FLOAT32_TOLERANCE) for a, b in zip(got[0] + [got[1]], want_weight + [want_bias])):
                raise Failed(
                    f"ParameterizedQLearning({describe_settings(settings)}), starting from {start}: after the feedback\n  "
                    + "\n  ".join(describe_step(s) for s in script[max(0, index - 5):index + 1])
                    + "\n" + diagnose(before, got, (want_weight, want_bias), step, target)
                )
            before = got
        values = agent.calls("q_value", VALID_PAIRS, returns=FINITE_NUMBER)
        for pair, value in zip(VALID_PAIRS, values, strict=True):
            want = q_of(*before, *pair)
            expect(close(float(value), want, FLOAT32_TOLERANCE),
                   f"after the script, q_value{pair} returned {value!r}, but the model's parameters give {want:.6g}")


# --- learning on the tram -----------------------------------------------------------

LEARNING_TRIALS = 200
# The mean utility of the last half of the trials may fall below the reference's by this
# much. Student and reference see the same environment seed and the same agent seed; a
# correct agent that draws its random numbers differently behaves like the reference with
# another agent seed. Measured over 400 pairs of reference runs with the same environment
# seed and different agent seeds, the gap had a standard deviation of 0.12 and never
# exceeded 0.44, so 0.75 (about 6 standard deviations) refuses a correct agent far less
# than once in a million. In those 800 runs the greedy policy after 200 trials was pi*
# every time, and so it was in 1000 further runs already after 50 trials (and after 75,
# 100, 125 and 150), so the policy after 200 trials is checked too.
LEARNING_TOLERANCE = 0.75


def check_learning(student: Session, reference: Session, rng: random.Random) -> None:
    """With epsilon 0.4 and learning rate 0.1 on the flaky tram, the agent earns as much as
    the reference in the second half of the trials, and its greedy policy is pi*."""
    optimal = value_iteration(MDP)
    settings = dict(actions=tram_action_table(MDP), num_states=len(MDP.states()), discount=1.0, epsilon=0.4,
                    learning_rate=0.1, seed=rng.randrange(2**31))
    agent_seed, simulation_seed = settings["seed"], rng.randrange(2**31)

    def late_utility(session: Session) -> tuple[float, Agent]:
        agent = session.new("ParameterizedQLearning", **settings)
        remote = RemoteAgent(agent, MDP.actions)
        try:
            run = simulate(MDP, remote, LEARNING_TRIALS, seed=simulation_seed, max_steps=500)
        except (ValueError, RuntimeError) as error:  # an invalid action, or a rollout that never ends
            raise Failed(f"ParameterizedQLearning on the flaky tram: {error}") from None
        remote.flush()
        return statistics.fmean(run.utilities[LEARNING_TRIALS // 2:]), agent

    theirs = reference.memo(("learning", agent_seed, simulation_seed), lambda: late_utility(reference)[0])
    mine, agent = late_utility(student)
    expect(mine >= theirs - LEARNING_TOLERANCE, (
        f"ParameterizedQLearning with epsilon 0.4 and learning rate 0.1 earned a mean utility of {mine:.3f} over "
        f"trials {LEARNING_TRIALS // 2 + 1}-{LEARNING_TRIALS} on the flaky tram; the reference earns {theirs:.3f} "
        f"(V*(1) = {optimal.values[1]:.3f}); more than {LEARNING_TOLERANCE} below it means the agent is not learning"
    ))
    chosen = agent.calls("pi", [(s,) for s in optimal.policy], returns=AN_ACTION)
    greedy = dict(zip(optimal.policy, chosen, strict=True))
    expect(greedy == optimal.policy,
           f"after {LEARNING_TRIALS} trials the greedy policy of your ParameterizedQLearning is {greedy}; "
           f"it should have found pi* = {optimal.policy}")


PARTS = {
    "epsilon_greedy": Part(check_epsilon_greedy, needs=("EpsilonGreedyQ",)),
    "update": Part(check_update, needs=("ParameterizedQLearning",)),
    "learning": Part(check_learning, needs=("ParameterizedQLearning",), seconds=60.0),
}
