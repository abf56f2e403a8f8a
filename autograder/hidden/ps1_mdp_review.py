"""Hidden tests of ps1_mdp_review: tabular model-free Monte Carlo, SARSA and Q-learning.

Every part judges behaviour, never one implementation:
- `epsilon_greedy`: action frequencies against the epsilon-greedy probabilities,
  from Q-values the test writes into the agent;
- `monte_carlo`, `q_learning`: Q after every step of scripted rollouts, against the
  reference agent fed the same script;
- `sarsa`: each update against the SARSA target built from the agent's own Q and
  the next action it commits to (which is random, so no fixed script can say it);
- `learning`: each agent on the flaky tram, against the reference agent.
"""

from __future__ import annotations

import random
import statistics

from rlcourse import FlakyTramMDP, simulate, value_iteration

from ..replies import ANYTHING, FINITE_NUMBER, valid_action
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
PAIRS = state_action_pairs(MDP)


def q_table(agent: Agent) -> dict[tuple, float]:
    """Every Q(s, a) of the agent, read through its `q_value` method in one round trip."""
    values = agent.calls("q_value", PAIRS, returns=FINITE_NUMBER)
    return dict(zip(PAIRS, (float(v) for v in values), strict=True))


def write_q_table(agent: Agent, values: dict[tuple, float]) -> None:
    agent.calls("set_q_value", [(s, a, v) for (s, a), v in values.items()], returns=ANYTHING)


def random_distinct_q(rng: random.Random) -> dict[tuple, float]:
    """Q-values for every pair, far enough apart that no state has a tie."""
    return {pair: round(rng.uniform(-6.0, 0.0), 3) + 0.001 * i for i, pair in enumerate(PAIRS)}


def agent_settings(rng: random.Random, **fixed) -> dict:
    """Constructor arguments: a discount that is not 1 (so a missing or shifted
    discount shows), a learning rate away from 1, a seed from the part's generator."""
    settings = dict(
        actions=tram_action_table(MDP),
        discount=rng.choice([0.5, 0.8, 0.9]),
        epsilon=0.4,
        learning_rate=rng.choice([0.1, 0.25, 0.4]),
        seed=rng.randrange(2**31),
    )
    settings.update(fixed)
    return settings


def describe_settings(settings: dict) -> str:
    return ", ".join(f"{k}={v}" for k, v in settings.items() if k in ("discount", "epsilon", "learning_rate"))


def first_difference(got: dict, want: dict) -> tuple | None:
    """The first (state, action) whose Q differs, or None."""
    return next((pair for pair in PAIRS if not close(got[pair], want[pair])), None)


# --- epsilon_greedy -------------------------------------------------------------

def check_epsilon_greedy(student: Session, reference: Session, rng: random.Random) -> None:
    """With probability epsilon a uniformly random valid action, else the greedy one."""
    calls_per_state = 1000
    for epsilon in (0.0, 1.0, 0.4):
        settings = agent_settings(rng, epsilon=epsilon)
        agent = student.new("EpsilonGreedyAgent", **settings)
        q = random_distinct_q(rng)
        write_q_table(agent, q)
        for state in MDP.states():
            if MDP.is_end(state):
                continue
            valid = MDP.actions(state)
            chosen = agent.calls("get_action", [(state,)] * calls_per_state, returns=valid_action(valid))
            greedy = max(valid, key=lambda a: q[(state, a)])
            for action in valid:
                p = epsilon / len(valid) + (1 - epsilon if action == greedy else 0.0)
                expect_frequency(chosen, calls_per_state, action, p, lambda count, lo, hi: (
                    f"with epsilon={epsilon} and Q-values {', '.join(f'Q({state}, {a!r})={q[(state, a)]:g}' for a in valid)}, "
                    f"get_action({state}) chose {action!r} {count} times in {calls_per_state} calls; "
                    f"epsilon-greedy chooses it with probability {p:g}, so between {lo} and {hi} times is expected"
                ))


# --- monte_carlo and q_learning: scripted rollouts against the reference ---------

def check_against_reference(class_name: str, *, allow_repeats: bool):
    """A part that feeds the same scripted rollouts to the student's and the
    reference's `class_name` and compares every Q-value after every step."""

    def check(student: Session, reference: Session, rng: random.Random) -> None:
        for _ in range(3):
            settings = agent_settings(rng)
            script = [step for _ in range(3) for step in scripted_rollout(MDP, rng, allow_repeats=allow_repeats)]
            key = (class_name, describe_settings(settings), settings["seed"], tuple(script))
            expected = reference.memo(key, lambda: q_tables_along(reference.new(class_name, **settings), script))
            mine = student.new(class_name, **settings)
            for index, step in enumerate(script):
                mine.call("incorporate_feedback", *step, returns=ANYTHING)
                got = q_table(mine)
                pair = first_difference(got, expected[index])
                if pair is not None:
                    raise Failed(
                        f"{class_name}({describe_settings(settings)}): after the feedback\n  "
                        + "\n  ".join(describe_step(s) for s in script[max(0, index - 7):index + 1])
                        + f"\nyour Q{pair} is {got[pair]:.6g}, but it should be {expected[index][pair]:.6g}."
                    )

    return check


def q_tables_along(agent: Agent, script: list[tuple]) -> list[dict]:
    """The agent's Q table after each step of `script`."""
    tables = []
    for step in script:
        agent.call("incorporate_feedback", *step, returns=ANYTHING)
        tables.append(q_table(agent))
    return tables


# --- sarsa: each update against the SARSA target ---------------------------------

def check_sarsa(student: Session, reference: Session, rng: random.Random) -> None:
    """Q(s, a) <- Q(s, a) + eta (r + gamma Q(s', a') - Q(s, a)), where a' is the action
    the agent then takes in s' (target r at the end); no other Q-value moves."""
    for epsilon in (1.0, 0.4):
        settings = agent_settings(rng, epsilon=epsilon)
        agent = student.new("SARSA", **settings)
        write_q_table(agent, random_distinct_q(rng))
        gamma, eta = settings["discount"], settings["learning_rate"]
        # Enough choices between two actions that an agent using the max instead of
        # Q(s', a') is caught (it survives each with probability at most 1 - epsilon/2).
        choices, steps = 0, 0
        while choices < 30 and steps < 500:
            state = MDP.start_state()
            action = agent.call("get_action", state, returns=valid_action(MDP.actions(state)))
            while not MDP.is_end(state):
                next_state = state if action == MDP.TRAM and rng.random() < 0.3 else (
                    2 * state if action == MDP.TRAM else state + 1)
                step = (state, action, float(rng.randint(-5, 3)), next_state, MDP.is_end(next_state))
                before = q_table(agent)
                agent.call("incorporate_feedback", *step, returns=ANYTHING)
                after = q_table(agent)
                if step[4]:
                    next_action, target = None, step[2]
                else:
                    next_action = agent.call("get_action", next_state, returns=valid_action(MDP.actions(next_state)))
                    target = step[2] + gamma * before[(next_state, next_action)]
                    choices += len(MDP.actions(next_state)) == 2
                want = dict(before)
                want[(state, action)] = before[(state, action)] + eta * (target - before[(state, action)])
                pair = first_difference(after, want)
                if pair is not None:
                    then = f", and then chose {next_action!r} in state {next_state}" if next_action else ""
                    raise Failed(
                        f"SARSA({describe_settings(settings)}): after the feedback {describe_step(step)}{then}, "
                        f"your Q{pair} is {after[pair]:.6g}, but it should be {want[pair]:.6g} "
                        f"(it was {before[pair]:.6g} before)."
                    )
                state, action = next_state, next_action
                steps += 1


# --- learning on the tram -----------------------------------------------------------

LEARNING_TRIALS = 600
# The mean utility of the last half of the trials may fall below the reference's by
# this much. Student and reference see the same environment seed; measured over 300
# pairs of reference runs with different agent seeds, the gap had a standard
# deviation of 0.07 to 0.08 and never exceeded 0.23, so 0.45 (about 6 standard
# deviations) refuses a correct agent far less than once in a million.
LEARNING_TOLERANCE = 0.45
# SARSA and Q-learning found pi* in 300 of 300 such runs; Monte Carlo, which
# estimates the exploring policy's values, in 296 of 300, so its policy is not checked.
MUST_FIND_PI_STAR = ("SARSA", "QLearning")


LEARNING_MAX_STEPS = 500

# The reference's learning runs are simulated inside the reference's own worker, in one
# request each (the reference is the instructor's code: nothing needs the grader's side
# of the simulation), where driving them from the grader took thousands of round trips and
# about a second at the start of every grading process. A test checks that both ways
# give the same utility.
REFERENCE_HELPERS = (f"""
def _hidden_reference_late_utility(class_name, settings, simulation_seed):
    import statistics
    from rlcourse import FlakyTramMDP, simulate
    mdp = FlakyTramMDP(num_locs={MDP.num_locs!r}, failure_prob={MDP.failure_prob!r})
    run = simulate(mdp, globals()[class_name](**settings), {LEARNING_TRIALS},
                   seed=simulation_seed, max_steps={LEARNING_MAX_STEPS})
    return statistics.fmean(run.utilities[{LEARNING_TRIALS // 2}:])
""",)


def mean_late_utility(session: Session, class_name: str, settings: dict, simulation_seed: int) -> tuple[float, Agent]:
    """The mean utility of the second half of LEARNING_TRIALS trials of a new agent
    on the flaky tram, simulated here (in the grader) through requests; and the agent."""
    agent = session.new(class_name, **settings)
    remote = RemoteAgent(agent, MDP.actions)
    try:
        run = simulate(MDP, remote, LEARNING_TRIALS, seed=simulation_seed, max_steps=LEARNING_MAX_STEPS)
    except (ValueError, RuntimeError) as error:  # an invalid action, or a rollout that never ends
        raise Failed(f"{class_name} on the flaky tram: {error}") from None
    remote.flush()
    return statistics.fmean(run.utilities[LEARNING_TRIALS // 2:]), agent


def check_learning(student: Session, reference: Session, rng: random.Random) -> None:
    """Each agent, with epsilon 0.4 and learning rate 0.1 on the flaky tram, earns as
    much as the reference in the second half of 600 trials; the greedy policies of
    SARSA and Q-learning are then pi*."""
    optimal = value_iteration(MDP)
    for class_name in ("ModelFreeMonteCarlo", "SARSA", "QLearning"):
        settings = dict(actions=tram_action_table(MDP), discount=1.0, epsilon=0.4, learning_rate=0.1,
                        seed=rng.randrange(2**31))
        agent_seed, simulation_seed = settings["seed"], rng.randrange(2**31)
        theirs = reference.memo((class_name, agent_seed, simulation_seed), lambda: reference.function(
            "_hidden_reference_late_utility", class_name, settings, simulation_seed, returns=FINITE_NUMBER))
        mine, agent = mean_late_utility(student, class_name, settings, simulation_seed)
        expect(mine >= theirs - LEARNING_TOLERANCE, (
            f"{class_name} with epsilon 0.4 and learning rate 0.1 earned a mean utility of {mine:.3f} over "
            f"trials {LEARNING_TRIALS // 2 + 1}-{LEARNING_TRIALS} on the flaky tram; the reference earns "
            f"{theirs:.3f} (V*(1) = {optimal.values[1]:.3f}); more than {LEARNING_TOLERANCE} below it "
            "means the agent is not learning"
        ))
        if class_name in MUST_FIND_PI_STAR:
            q = q_table(agent)
            greedy = {s: max(MDP.actions(s), key=lambda a: q[(s, a)]) for s in optimal.policy}
            expect(greedy == optimal.policy,
                   f"after {LEARNING_TRIALS} trials the greedy policy of your {class_name} is {greedy}; "
                   f"it should have found pi* = {optimal.policy}")


PARTS = {
    "epsilon_greedy": Part(check_epsilon_greedy, needs=("EpsilonGreedyAgent",)),
    "monte_carlo": Part(check_against_reference("ModelFreeMonteCarlo", allow_repeats=False), needs=("ModelFreeMonteCarlo",)),
    "sarsa": Part(check_sarsa, needs=("SARSA",)),
    "q_learning": Part(check_against_reference("QLearning", allow_repeats=True), needs=("QLearning",)),
    "learning": Part(check_learning, needs=("ModelFreeMonteCarlo", "SARSA", "QLearning"), seconds=90.0),
}
