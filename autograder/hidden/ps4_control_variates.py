"""Hidden tests of ps4_control_variates: estimators of a mean, a softmax policy,
REINFORCE with rewards-to-go and a learned baseline, and a one-step actor-critic.

Every part judges behaviour, never one implementation:
- `estimators`, `control_variate`: the exact mean, and the sample mean and sample
  variance of many draws of each estimator (one round trip per batch, through the
  notebook's locked `draw_samples`) against the estimator's exact mean and variance,
  computed here by enumerating its outcomes;
- `softmax_policy`: the policy's probabilities against the softmax of the logits the
  test writes into it, and its action frequencies against those probabilities;
- `reinforce_baseline`, `actor_critic`: every parameter after every step of scripted
  rollouts from random initial parameters, against the reference fed the same script;
- `learning`: both agents on the flaky tram, against the reference agents.
"""

from __future__ import annotations

import math
import random
import statistics

from rlcourse import FlakyTramMDP, simulate, value_iteration

from ..replies import ANYTHING, FINITE_NUMBER, Returns, dict_of, list_of, matrix_of, record, valid_action
from ..session import Agent, RemoteAgent, Session
from .common import (
    FREQUENCY_FALSE_ALARM,
    Failed,
    Part,
    expect_frequency,
    close,
    describe_step,
    expect,
    scripted_rollout,
    tram_action_table,
)

MDP = FlakyTramMDP(num_locs=6, failure_prob=0.1)
ACTION_NAMES = ["walk", "tram"]
LECTURE_POINTS = [-4.0, -6.0, 6.0, 8.0]
LECTURE_OFFSETS = [-6.0, -6.0, 6.0, 6.0]

# --- estimators: exact moments by enumeration --------------------------------------

# Draws per estimator and configuration, in one round trip each.
NUM_SAMPLES = 20000
# A sample mean (or sample variance) may be this many of its standard errors from the
# exact value. Under the normal approximation 7 standard errors are exceeded with
# probability 2.6e-12; with n = 20000 the skewness of these statistics (below 3 for all
# of them) changes that tail by at most a factor exp(z^3 skew / (6 sqrt n)) < 4 (Cramér),
# so the 24 checks of a grading refuse a correct estimator far less than once in a million
# (FREQUENCY_FALSE_ALARM per check). The bugs they catch are tens of standard errors off.
Z = 7.0
assert 2 * 0.5 * math.erfc(Z / math.sqrt(2)) * 4 < FREQUENCY_FALSE_ALARM


class Outcomes:
    """A discrete distribution (values with probabilities), plus optional independent
    standard normal noise: its exact mean, variance and fourth central moment."""

    def __init__(self, pairs, noise=False):
        self.pairs = [(float(v), float(p)) for v, p in pairs if p > 0]
        self.noise = noise

    def mean(self) -> float:
        return sum(p * v for v, p in self.pairs)

    def central(self, k: int) -> float:
        m = self.mean()
        return sum(p * (v - m) ** k for v, p in self.pairs)

    def variance(self) -> float:
        return self.central(2) + (1.0 if self.noise else 0.0)

    def fourth(self) -> float:
        if not self.noise:
            return self.central(4)
        # E[(Y + e)^4] for centred Y and e ~ N(0, 1) independent: E Y^4 + 6 E Y^2 + 3.
        return self.central(4) + 6 * self.central(2) + 3.0


def probabilities(weights):
    total = sum(weights)
    return [w / total for w in weights]


def single_outcomes(points, weights, *_):
    return Outcomes(zip(points, probabilities(weights)))


def two_sample_outcomes(points, weights, *_):
    p = probabilities(weights)
    return Outcomes(((points[i] + points[j]) / 2, p[i] * p[j]) for i in range(len(p)) for j in range(len(p)))


def noisy_outcomes(points, weights, *_):
    return Outcomes(zip(points, probabilities(weights)), noise=True)


def control_variate_outcomes(points, weights, offsets):
    p = probabilities(weights)
    offset_mean = sum(pi * c for pi, c in zip(p, offsets))
    return Outcomes(zip([x - c + offset_mean for x, c in zip(points, offsets)], p))


def describe_arguments(arguments) -> str:
    names = ("points", "weights", "offsets")
    return ", ".join(f"{name}={[round(v, 4) for v in values]}" for name, values in zip(names, arguments))


def check_estimator(student: Session, name: str, arguments: list, outcomes: Outcomes, rng: random.Random) -> None:
    """Draw NUM_SAMPLES values of the estimator `name` and compare their mean and
    variance with the exact ones."""
    samples = Returns(f"{NUM_SAMPLES} finite numbers: {name}({describe_arguments(arguments)}, rng) must return a "
                      "finite number every time", list_of(NUM_SAMPLES, FINITE_NUMBER).accepts)
    values = student.function("draw_samples", name, arguments, NUM_SAMPLES, rng.randrange(2**31), returns=samples)
    n = NUM_SAMPLES
    mean = math.fsum(values) / n
    variance = math.fsum((v - mean) ** 2 for v in values) / (n - 1)
    exact_mean, exact_variance = outcomes.mean(), outcomes.variance()
    call = f"{name}({describe_arguments(arguments)}, rng)"
    if exact_variance < 1e-12:
        other = next((v for v in values if abs(v - exact_mean) > 1e-9 * max(1.0, abs(exact_mean))), None)
        if other is not None:
            raise Failed(f"{call} always equals {exact_mean:.6g} here (its variance is 0), but it returned "
                         f"other values, for example {other:.6g}")
        return
    mean_error = Z * math.sqrt(exact_variance / n)
    expect(abs(mean - exact_mean) <= mean_error, (
        f"{n} values of {call} have a mean of {mean:.4f}; the estimator's exact mean is {exact_mean:.4f} (the true "
        f"mean of the points, since it must be unbiased), and a correct estimator lands within {mean_error:.4f} of it. "
        "Is every index drawn with probability weights[i] / sum(weights)?"
    ))
    variance_error = Z * math.sqrt(max(outcomes.fourth() - exact_variance ** 2 * (n - 3) / (n - 1), 0.0) / n)
    expect(abs(variance - exact_variance) <= variance_error, (
        f"{n} values of {call} have a variance of {variance:.4f}; the estimator's exact variance is "
        f"{exact_variance:.4f}, and a correct estimator lands within {variance_error:.4f} of it"
    ))


def estimator_configurations(rng: random.Random) -> list[tuple[list, list]]:
    """The lecture's points with its unnormalised uniform weights and with the 2026
    edition's weights, and a random set of points with weights that do not sum to 1."""
    size = rng.randint(3, 6)
    points = [float(rng.randint(-9, 9)) for _ in range(size)]
    weights = [round(rng.uniform(0.2, 3.0), 2) for _ in range(size)]
    return [(LECTURE_POINTS, [0.1] * 4), (LECTURE_POINTS, [0.1, 0.4, 0.2, 0.3]), (points, weights)]


def check_estimators(student: Session, reference: Session, rng: random.Random) -> None:
    """true_mean exactly; single_sample, two_sample_mean and noisy_sample unbiased with
    the variance of independent draws."""
    configurations = estimator_configurations(rng)
    for points, weights in configurations:
        got = student.function("true_mean", points, weights, returns=FINITE_NUMBER)
        want = sum(x * p for x, p in zip(points, probabilities(weights)))
        expect(close(got, want, 1e-9), (
            f"true_mean({points}, {weights}) returned {got!r}; it should be {want:.6g}, the sum of x_i * p_i with "
            "p_i = weights[i] / sum(weights)"
        ))
    for points, weights in configurations:
        for name, outcomes in (("single_sample", single_outcomes), ("two_sample_mean", two_sample_outcomes),
                               ("noisy_sample", noisy_outcomes)):
            check_estimator(student, name, [points, weights], outcomes(points, weights), rng)


def check_control_variate(student: Session, reference: Session, rng: random.Random) -> None:
    """x_I - (c_I - E[c]): unbiased, with the variance of x - c, for offsets of any mean."""
    points, weights = estimator_configurations(rng)[2]
    configurations = [
        (LECTURE_POINTS, [0.1] * 4, LECTURE_OFFSETS),
        (LECTURE_POINTS, [0.1, 0.4, 0.2, 0.3], [c + 10.0 for c in LECTURE_OFFSETS]),
        (points, weights, [x + float(rng.randint(-3, 3)) - 2.0 for x in points]),
        (points, weights, [float(rng.randint(-5, 5)) for _ in points]),
    ]
    for points, weights, offsets in configurations:
        check_estimator(student, "control_variate_sample", [points, weights, offsets],
                        control_variate_outcomes(points, weights, offsets), rng)


# --- agents: settings, parameters ---------------------------------------------------

PARAMETER_NAMES = ("policy.weight", "value.weight")
# What the locked get_parameters returns: theta (a row per action, a column per state) and w.
PARAMETERS = record({"policy.weight": matrix_of(len(ACTION_NAMES), len(MDP.states())),
                     "value.weight": matrix_of(1, len(MDP.states()))})
# action_probabilities(state): numbers keyed by action; which actions is the part's to judge.
PROBABILITIES = dict_of(FINITE_NUMBER)
# float32 torch: student and reference add the same terms, maybe in another order.
TORCH_TOLERANCE = 1e-5


def agent_settings(rng: random.Random, **fixed) -> dict:
    settings = dict(
        actions=tram_action_table(MDP),
        states=MDP.states(),
        all_actions=list(ACTION_NAMES),
        discount=rng.choice([0.5, 0.8, 0.9]),
        learning_rate=rng.choice([0.1, 0.25, 0.5]),
        value_learning_rate=rng.choice([0.1, 0.3, 0.5]),
        seed=rng.randrange(2**31),
    )
    settings.update(fixed)
    return settings


def describe_settings(settings: dict) -> str:
    return ", ".join(f"{k}={settings[k]}" for k in ("discount", "learning_rate", "value_learning_rate"))


def random_parameters(rng: random.Random, scale: float = 1.0) -> dict:
    """Initial parameters with every entry nonzero (the end state's too, so a critic
    that bootstraps from the end shows)."""
    n, k = len(MDP.states()), len(ACTION_NAMES)

    def entry(lo, hi):
        return round(rng.choice([-1, 1]) * rng.uniform(lo, hi), 3)

    return {
        "policy.weight": [[entry(0.1, scale) for _ in range(n)] for _ in range(k)],
        "value.weight": [[-abs(entry(0.5, 4.0)) for _ in range(n)]],
    }


def flat_parameters(values: dict) -> dict[str, float]:
    """{"policy.weight[0][3]": value, ...} for every parameter in `values`, what the
    agent's get_parameters() returned (a reply that PARAMETERS accepted)."""
    return {f"{name}[{i}][{j}]": float(x) for name in PARAMETER_NAMES
            for i, row in enumerate(values[name]) for j, x in enumerate(row)}


def describe_parameter(name: str) -> str:
    """"policy.weight[1][2]" -> a reader's description."""
    if name.startswith("policy.weight"):
        row, column = (int(x) for x in name[len("policy.weight["):-1].split("]["))
        return f"{name} (the logit of {ACTION_NAMES[row]!r} in state {MDP.states()[column]})"
    if name.startswith("value.weight"):
        column = int(name[len("value.weight[0]["):-1])
        return f"{name} (the critic's weight of state {MDP.states()[column]})"
    return name


# --- softmax_policy -------------------------------------------------------------------

CALLS_PER_STATE = 1000


def softmax(logits: list[float]) -> list[float]:
    top = max(logits)
    exps = [math.exp(z - top) for z in logits]
    return [e / sum(exps) for e in exps]


def check_softmax_policy(student: Session, reference: Session, rng: random.Random) -> None:
    """pi(s) is the softmax of the valid actions' logits; get_action samples from it."""
    for parameters in (None, random_parameters(rng, scale=0.8)):
        settings = agent_settings(rng)
        agent = student.new("SoftmaxPolicy", **settings)
        if parameters is not None:
            agent.call("set_parameters", parameters, returns=ANYTHING)
        weight = parameters["policy.weight"] if parameters else [[0.0] * 6, [0.0] * 6]
        shown = "all parameters zero" if parameters is None else f"policy.weight={weight}"
        states = [s for s in MDP.states() if not MDP.is_end(s)]
        probabilities_got = agent.calls("action_probabilities", [(s,) for s in states], returns=PROBABILITIES)
        for state, got in zip(states, probabilities_got, strict=True):
            valid = MDP.actions(state)
            column = MDP.states().index(state)
            logits = [weight[ACTION_NAMES.index(a)][column] for a in valid]
            want = dict(zip(valid, softmax(logits)))
            expect(isinstance(got, dict) and set(got) == set(valid), (
                f"with {shown}, pi({state}) gave probabilities for {sorted(got) if isinstance(got, dict) else got!r}; "
                f"it must give one per valid action {valid}, in the order of self.actions(state)"
            ))
            for action in valid:
                expect(close(got[action], want[action], TORCH_TOLERANCE), (
                    f"with {shown}, pi({state}) gives {action!r} the probability {got[action]:.6g}; the softmax of "
                    f"the valid actions' logits gives {want[action]:.6g}"
                ))
        for state, probabilities_state in zip(states, probabilities_got, strict=True):
            valid = MDP.actions(state)
            calls = CALLS_PER_STATE if len(valid) > 1 else 30
            chosen = agent.calls("get_action", [(state,)] * calls, returns=valid_action(valid))
            for action in valid:
                expect_frequency(chosen, calls, action, probabilities_state[action], lambda count, lo, hi: (
                    f"with {shown}, get_action({state}) chose {action!r} {count} times in {calls} calls; your pi({state}) "
                    f"gives it the probability {probabilities_state[action]:.4f}, so between {lo} and {hi} times is "
                    "expected: sample from pi, do not take the most likely action"
                ))


# --- reinforce_baseline and actor_critic: scripted rollouts against the reference ------

def parameters_along(agent: Agent, script: list[tuple]) -> list[dict]:
    """The agent's parameters after each step of `script` (one round trip for the lot)."""
    requests = []
    for step in script:
        requests += [agent.request("incorporate_feedback", *step, returns=ANYTHING),
                     agent.request("get_parameters", returns=PARAMETERS)]
    answers = agent.session.batch(requests)
    return [flat_parameters(values) for values in answers[1::2]]


def check_against_reference(class_name: str):
    """A part that feeds the same scripted rollouts, from the same random initial
    parameters, to the student's and the reference's `class_name`, and compares every
    parameter after every step."""

    def check(student: Session, reference: Session, rng: random.Random) -> None:
        for _ in range(3):
            settings = agent_settings(rng)
            parameters = random_parameters(rng)
            script = [step for _ in range(3) for step in scripted_rollout(MDP, rng, allow_repeats=True)]
            context = f"{class_name}({describe_settings(settings)})"

            def expected_parameters():
                agent = reference.new(class_name, **settings)
                agent.call("set_parameters", parameters, returns=ANYTHING)
                return parameters_along(agent, script)

            key = (class_name, describe_settings(settings), repr(parameters), tuple(script))
            expected = reference.memo(key, expected_parameters)
            mine = student.new(class_name, **settings)
            mine.call("set_parameters", parameters, returns=ANYTHING)
            seen = parameters_along(mine, script)
            for index, (step, got) in enumerate(zip(script, seen, strict=True)):
                wrong = next((name for name in expected[index] if not close(got[name], expected[index][name], TORCH_TOLERANCE)), None)
                if wrong is not None:
                    before = expected[index - 1][wrong] if index else None
                    was = f" (it was {before:.6g} before this step)" if before is not None else ""
                    raise Failed(
                        f"{context}, starting from the parameters {parameters}: after the feedback\n  "
                        + "\n  ".join(describe_step(s) for s in script[max(0, index - 7):index + 1])
                        + f"\nyour {describe_parameter(wrong)} is {got[wrong]:.6g}, but it should be "
                        f"{expected[index][wrong]:.6g}{was}."
                    )

    return check


# --- learning on the tram --------------------------------------------------------------

LEARNING_TRIALS = 300
# The mean utility of the last half of the trials may fall below the reference's by this
# much. Student and reference see the same environment seed; measured over 200 pairs of
# reference runs with different agent seeds (learning rates 0.1, zero start), the gap had a
# standard deviation of 0.063 (REINFORCE with baseline) and 0.065 (actor-critic) and never
# exceeded 0.18 in absolute value, so 0.4 (6 standard deviations) refuses a correct agent
# far less than once in a million. The reference earns about -4.32 there; the uniform
# policy it starts from is worth V(1) = -5.49, so an agent that does not learn is caught.
LEARNING_TOLERANCE = 0.4


def check_learning(student: Session, reference: Session, rng: random.Random) -> None:
    """Each agent, with learning rates 0.1 from zero parameters on the flaky tram, earns
    as much as the reference in the second half of 300 trials."""
    optimal = value_iteration(MDP)
    for class_name in ("ReinforceWithBaseline", "ActorCritic"):
        settings = agent_settings(rng, discount=1.0, learning_rate=0.1, value_learning_rate=0.1)
        agent_seed, simulation_seed = settings["seed"], rng.randrange(2**31)

        def mean_late_utility(session: Session) -> float:
            remote = RemoteAgent(session.new(class_name, **settings), MDP.actions)
            try:
                run = simulate(MDP, remote, LEARNING_TRIALS, seed=simulation_seed, max_steps=500)
            except (ValueError, RuntimeError) as error:  # an invalid action, or a rollout that never ends
                raise Failed(f"{class_name} on the flaky tram: {error}") from None
            remote.flush()
            return statistics.fmean(run.utilities[LEARNING_TRIALS // 2:])

        theirs = reference.memo(("learning", class_name, agent_seed, simulation_seed), lambda: mean_late_utility(reference))
        mine = mean_late_utility(student)
        expect(mine >= theirs - LEARNING_TOLERANCE, (
            f"{class_name} with learning rates 0.1 earned a mean utility of {mine:.3f} over trials "
            f"{LEARNING_TRIALS // 2 + 1}-{LEARNING_TRIALS} on the flaky tram; the reference earns {theirs:.3f} "
            f"(V*(1) = {optimal.values[1]:.3f}); more than {LEARNING_TOLERANCE} below it means the agent is not learning"
        ))


PARTS = {
    "estimators": Part(check_estimators, needs=("true_mean", "single_sample", "two_sample_mean", "noisy_sample")),
    "control_variate": Part(check_control_variate, needs=("control_variate_sample",)),
    "softmax_policy": Part(check_softmax_policy, needs=("SoftmaxPolicy",)),
    "reinforce_baseline": Part(check_against_reference("ReinforceWithBaseline"), needs=("ReinforceWithBaseline",)),
    "actor_critic": Part(check_against_reference("ActorCritic"), needs=("ActorCritic",)),
    "learning": Part(check_learning, needs=("ReinforceWithBaseline", "ActorCritic"), seconds=90.0),
}
