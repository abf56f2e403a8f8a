"""ps1's learning part: each agent in two towns whose best policies differ, against the reference.

The reference runs its trials inside its own worker (REFERENCE_HELPERS)."""

from __future__ import annotations

import random
from functools import partial

from rlcourse import MDP as MarkovDecisionProcess
from rlcourse import FlakyTramMDP, Simulation, value_iteration

from ..replies import FINITE_NUMBER
from ..session import Agent, Session
from .common import describe_town as common_describe_town
from .common import expect, late_mean_utility, simulate_remote_runs, tram_action_table
from .ps1_scripts import MDP, q_table
from .side_by_side import RemoteRun


class RenamedTown(MarkovDecisionProcess):
    """`town` with every location numbered `offset` higher: the same town under names the
    course tram does not have, so an agent that asks the notebook's MDP for its actions
    fails there. A correct agent does exactly the same in both (its random draws and its
    choices do not depend on the names), so it earns what it earns in `town`, where the
    reference runs."""

    def __init__(self, town: FlakyTramMDP, offset: int = 100):
        self.town, self.offset = town, offset
        self.walk_cost, self.tram_cost = town.walk_cost, town.tram_cost

    def start_state(self):
        return self.town.start_state() + self.offset

    def is_end(self, state) -> bool:
        return self.town.is_end(state - self.offset)

    def actions(self, state) -> list:
        return self.town.actions(state - self.offset)

    def successors(self, state, action) -> list:
        steps = self.town.successors(state - self.offset, action)
        return [step._replace(state=step.state + self.offset) for step in steps]

    def discount(self) -> float:
        return self.town.discount()

    def states(self) -> list:
        return [state + self.offset for state in self.town.states()]


# The course tram, and a town with the same states and actions where walking costs 3 and
# the tram 1: there pi*(1) is the tram (Q* -5.22 against -7.11 for walking), on the course
# tram it is to walk (-4.22 against -5.32). Every trial starts in location 1. The agents
# meet both towns under the same new names (locations 101 to 106), so nothing but the
# rewards tells the towns apart, and the notebook's MDP knows neither; the reference runs
# them as they are.
TOWNS = (RenamedTown(MDP), RenamedTown(FlakyTramMDP(num_locs=6, failure_prob=0.1, walk_cost=3.0, tram_cost=1.0)))


def unrenamed(town) -> FlakyTramMDP:
    """The town under its own names, where the reference runs."""
    return town.town if isinstance(town, RenamedTown) else town


# Each agent's settings and number of trials. Monte Carlo's estimates are the noisiest
# (whole returns, a walk costing 3), so it explores less and learns more slowly, for longer.
LEARNERS = {
    "ModelFreeMonteCarlo": (dict(epsilon=0.3, learning_rate=0.05), 700),
    "SARSA": (dict(epsilon=0.4, learning_rate=0.1), 400),
    "QLearning": (dict(epsilon=0.4, learning_rate=0.1), 400),
}
LEARNING_MAX_STEPS = 500

# (a) The mean utility of the last half of the trials may fall below the reference's by
# this much in each town. Student and reference see the same environment seed; measured
# in-process with the solution's classes, at the settings above, over 500 pairs of
# reference runs (different agent seeds) per class and town, the gap had a standard
# deviation of at most 0.085 on the course tram (largest 0.27) and 0.42 in the other town
# (largest 1.36): each tolerance is over 6 standard deviations, so a correct agent is
# refused far less than once in a million gradings (normal approximation).
LEARNING_TOLERANCE = (0.55, 2.6)  # the course tram, the other town

# (b) In the last half of the trials, the share whose first action (in state 1) is the
# town's pi*(1), on the course tram plus in the other town, must be at least this.
# Measured the same way (1000 runs per class and town): each share's mean was 0.80
# (SARSA, Q-learning) or 0.85 (Monte Carlo), its standard deviation at most 0.028, so the
# sum's is at most 0.04 and 1.2 is over 10 standard deviations below every mean (normal
# approximation). Monte Carlo's share in the other town has the longest left tail: over
# 4000 more runs its smallest was 0.56, 1 in 1000 below 0.65, while its share on the
# course tram was never below 0.79; to fail, a sum needs one share under 0.41. False
# alarm far under 1e-6.
# Miss rate 0 for an agent whose choices do not depend on the rewards (a fixed controller,
# a hard-coded pi*, one that explores around it): both towns' runs use the same agent seed
# and the same environment seed, so such an agent takes the same first actions in both;
# its two shares (of walking, then of the tram) add up to exactly 1.
FIRST_ACTION_FLOOR = 1.2

# (c) Q-learning's greedy policy is then pi* in the other town (the smallest margin of a
# pi* action over another was 1.90 on average, standard deviation 0.077, never under 1.55
# in 1000 runs: 24 standard deviations), and its pi*(1) on the course tram (margin 1.10,
# standard deviation 0.094, never under 0.58 in 1000 runs: 11 standard deviations). The
# course tram's other states are not checked: the reference's greedy policy differed
# from pi* in state 3 (Q* -2.22 against -3) in 6 of 2000 runs of 600 trials, and in 4
# of 1000 of 400 trials.

# The reference's learning runs are simulated inside the reference's own worker, in one
# request each (the reference is the instructor's code: nothing needs the grader's side
# of the simulation), where driving them from the grader took thousands of round trips and
# about a second at the start of every grading process. A test checks that both ways
# give the same utility.
REFERENCE_HELPERS = (
    f"""
def _hidden_reference_late_utility(class_name, settings, simulation_seed, trials={LEARNERS["SARSA"][1]},
                                   walk_cost=1.0, tram_cost=2.0):
    import statistics
    from rlcourse import FlakyTramMDP, simulate
    mdp = FlakyTramMDP(num_locs={MDP.num_locs!r}, failure_prob={MDP.failure_prob!r}, walk_cost=walk_cost,
                       tram_cost=tram_cost)
    run = simulate(mdp, globals()[class_name](**settings), trials, seed=simulation_seed, max_steps={LEARNING_MAX_STEPS})
    return statistics.fmean(run.utilities[trials // 2:])
""",
)


def learning_run(
    session: Session, class_name: str, settings: dict, simulation_seed: int, town: MarkovDecisionProcess, trials: int
) -> RemoteRun:
    """`trials` trials, traced, of a new agent in `town`."""
    agent = session.new(class_name, **settings)
    return RemoteRun(agent, town, trials, simulation_seed, class_name, LEARNING_MAX_STEPS, trace=True)


def late_half(simulation: Simulation, town: MarkovDecisionProcess) -> tuple[float, float]:
    """The mean utility of the last half of the trials, and the share of those whose
    first action is the town's pi* there (at the start)."""
    best = value_iteration(town).policy[town.start_state()]
    trials = len(simulation.utilities)
    late = simulation.traces[trials // 2 :]
    share = sum(trace[0].action == best for trace in late) / len(late)
    return late_mean_utility(simulation), share


def mean_late_utility(
    session: Session,
    class_name: str,
    settings: dict,
    simulation_seed: int,
    town: FlakyTramMDP = MDP,
    trials: int = LEARNERS["SARSA"][1],
) -> tuple[float, Agent]:
    """The mean utility of the last half of a new agent's trials in `town`, simulated here
    (in the grader) through requests, and the agent."""
    run = learning_run(session, class_name, settings, simulation_seed, town, trials)
    return late_half(simulate_remote_runs([run])[0], town)[0], run.agent


def describe_town(town) -> str:
    """The town by its fares, and by its locations where they are not the course tram's."""
    renamed = ""
    if isinstance(town, RenamedTown):
        renamed = f" (locations {town.offset + 1} to {town.offset + town.town.num_locs})"
    return common_describe_town(town) + renamed


def check_learning(student: Session, reference: Session, rng: random.Random) -> None:
    """Each agent, on the course tram and in a town with other fares (with the same agent
    seed and environment seed in both), (a) earns as much as the reference in the last
    half of its trials, and (b) mostly starts with each town's pi* there; (c) Q-learning's
    greedy policy is then pi* in the other town, and pi* at the start on the course tram."""
    checks, runs = [], []  # for each run, in order: (its learner, its town's index, its town, the reference's utility)
    for class_name, (chosen, trials) in LEARNERS.items():
        seed, simulation_seed = rng.randrange(2**31), rng.randrange(2**31)
        for index, town in enumerate(TOWNS):
            plain = unrenamed(town)
            settings = dict(actions=tram_action_table(town), discount=1.0, seed=seed, **chosen)
            key = (class_name, seed, simulation_seed, trials, plain.walk_cost, plain.tram_cost)
            theirs = reference.memo(
                key,
                partial(
                    reference.function,
                    "_hidden_reference_late_utility",
                    class_name,
                    settings | dict(actions=tram_action_table(plain)),
                    simulation_seed,
                    trials,
                    plain.walk_cost,
                    plain.tram_cost,
                    returns=FINITE_NUMBER,
                ),
            )
            checks.append((class_name, index, town, float(theirs)))
            runs.append(learning_run(student, class_name, settings, simulation_seed, town, trials))
    # Every learner's run in every town is stepped side by side: one round trip a step.
    simulations = simulate_remote_runs(runs)
    for class_name, (chosen, trials) in LEARNERS.items():
        what = f"{class_name} with epsilon {chosen['epsilon']} and learning rate {chosen['learning_rate']}"
        shares = []
        for (learner, index, town, theirs), run, simulation in zip(checks, runs, simulations, strict=True):
            if learner != class_name:
                continue
            (mine, share), agent = late_half(simulation, town), run.agent
            optimal, start = value_iteration(town), town.start_state()
            tolerance = LEARNING_TOLERANCE[index]
            expect(
                mine >= theirs - tolerance,
                (
                    f"{what}, on {describe_town(town)}, earned a mean utility of {mine:.3f} over trials "
                    f"{trials // 2 + 1}-{trials}; the reference earns {theirs:.3f} (V*({start}) = "
                    f"{optimal.values[start]:.3f}); more than {tolerance} below it means the agent is not learning"
                ),
            )
            shares.append(
                (share, f"{share:.0%} of them on {describe_town(town)}, where pi*({start}) = {optimal.policy[start]!r}")
            )
            if class_name == "QLearning":
                checked = optimal.policy if index == 1 else {start: optimal.policy[start]}
                expect_greedy(agent, town, checked, optimal.policy, trials)
        expect(
            sum(share for share, _ in shares) >= FIRST_ACTION_FLOOR,
            (
                f"{what} took pi*'s action at the start of trials {trials // 2 + 1}-{trials}: "
                f"{' and '.join(text for _, text in shares)}; "
                f"an agent that learnt each town's pi* takes it about {1 - chosen['epsilon'] / 2:.0%} of the time in "
                "each "
                f"(together at least {FIRST_ACTION_FLOOR:.0%} is expected), one whose choices ignore the rewards 100% "
                "together: the agent's choices must come from what it learnt in each town"
            ),
        )


def expect_greedy(agent: Agent, town, checked: dict, policy: dict, trials: int) -> None:
    """Fail unless the agent's greedy policy in `town` takes the `checked` actions."""
    q = q_table(agent, town)
    greedy = {s: max(town.actions(s), key=lambda a: q[(s, a)]) for s in policy}
    wrong = sorted(s for s in checked if greedy[s] != checked[s])
    expect(
        not wrong,
        (
            f"after {trials} trials on {describe_town(town)} the greedy policy of your QLearning is {greedy}; "
            f"it should have found pi* = {policy} (it differs in {wrong})"
        ),
    )
