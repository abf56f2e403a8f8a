"""Hidden tests of ps2_function_approximation, the part `learning`: the agent in two towns.

The course's tram and a town with the same states and actions but other fares: in each,
the agent earns about what the reference earns, its greedy action is that town's pi*
where the towns' pi* differ, and it still explores there as epsilon-greedy does.
"""

from __future__ import annotations

import random

from rlcourse import FlakyTramMDP, value_iteration

from ..replies import valid_action
from ..session import Session
from .common import expect, expect_frequency, late_mean_utility, simulate_remote_runs, tram_action_table
from .ps2_model import AN_ACTION
from .side_by_side import RemoteRun

# The course's tram, and a town with the same states and actions where walking costs 2
# and the tram 1: there pi*(1) is the tram (in the course's tram it is walking), and
# every trial starts in 1. An agent whose choices do not depend on the rewards it is fed
# (a fixed controller, a hard-coded pi*) has the same greedy policy in both towns, so it
# fails the policy check in at least one: its miss rate is 0.
COURSE_TRAM = "the course's tram"
SWAPPED_FARES = "a town where walking costs 2 and the tram 1"
TOWNS = {
    COURSE_TRAM: FlakyTramMDP(num_locs=6, failure_prob=0.1),
    SWAPPED_FARES: FlakyTramMDP(num_locs=6, failure_prob=0.1, walk_cost=2.0, tram_cost=1.0),
}
# The states where the towns' pi* differ (state 1); the policy is checked there.
WHERE_TOWNS_DIFFER = sorted(
    s
    for s, a in value_iteration(TOWNS[COURSE_TRAM]).policy.items()
    if value_iteration(TOWNS[SWAPPED_FARES]).policy[s] != a
)
LEARNING_TRIALS = 150
# In each town the mean utility of the last half of the trials may fall below the
# reference's by this much. Student and reference see the same environment seed and the
# same agent seed; a correct agent that draws its random numbers differently behaves like
# the reference with another agent seed. Measured in-process with the solution's classes
# over 850 pairs of reference runs per town, each pair with one environment seed and two
# agent seeds: the gap had a standard deviation of 0.134 in the course's tram (largest
# 0.64) and 0.317 in the other town (largest 1.08; its tram is cheap and fails, so its
# utilities vary more). The tolerances are 7.5 and 6.3 standard deviations (the course's
# tail is heavier than a normal one, so it gets more): a correct agent is refused less
# than once in 1e9 per town by the normal tail, and neither came near in the 850 pairs.
# The greedy action at 1 was that town's pi*(1) in all 1700 runs per town; in 600 runs
# per town where its margin was recorded (how far Q(1, pi*(1)) is above the other
# action's), it was at least 0.71 in the course's tram (mean 1.00, standard deviation
# 0.089) and 0.48 in the other town (mean 0.92, standard deviation 0.078): more than 11
# standard deviations from a wrong choice. (At 2 and 3, where the towns' pi* agree, the
# margin fell below 0 once in 1100 runs: the policy there is not checked.)
LEARNING_TOLERANCE = {COURSE_TRAM: 1.0, SWAPPED_FARES: 2.0}
# After the trials, get_action at 1 must still be epsilon-greedy with epsilon 0.4: it
# chooses the greedy action in 1000 calls as often as probability 0.8 allows (false alarm
# 1e-8 per town, exact binomial tails). Against a learner that stops exploring (it always
# chooses the greedy action) the miss rate is 0 (1000 is above the bound 869); against one
# that explores half as often (probability 0.9) it is 9.7e-4 per town, 9e-7 for both.
EXPLORATION_CALLS = 1000


def learning_run(session: Session, mdp: FlakyTramMDP, settings: dict, simulation_seed: int) -> RemoteRun:
    """LEARNING_TRIALS trials of a new agent in `mdp`."""
    agent = session.new("ParameterizedQLearning", **settings)
    return RemoteRun(agent, mdp, LEARNING_TRIALS, simulation_seed, "ParameterizedQLearning")


def check_learning(student: Session, reference: Session, rng: random.Random) -> None:
    """With epsilon 0.4 and learning rate 0.1, in each of two towns (the course's tram and
    one with other fares), the agent earns as much as the reference in the second half of
    the trials, its greedy policy is that town's pi* where the towns' pi* differ, and it
    still explores there as epsilon-greedy does."""
    plans = []  # (where, mdp, the agent's settings, the simulation seed, the reference's utility)
    for where, mdp in TOWNS.items():
        settings = dict(
            actions=tram_action_table(mdp),
            num_states=len(mdp.states()),
            discount=1.0,
            epsilon=0.4,
            learning_rate=0.1,
            seed=rng.randrange(2**31),
        )
        simulation_seed = rng.randrange(2**31)
        theirs = reference.memo(
            ("learning", repr(mdp), settings["seed"], simulation_seed),
            lambda: late_mean_utility(
                simulate_remote_runs([learning_run(reference, mdp, settings, simulation_seed)])[0]
            ),
        )
        plans.append((where, mdp, settings, simulation_seed, theirs))
    # The runs in the two towns are stepped side by side: one round trip a step.
    runs = [learning_run(student, mdp, settings, seed) for _, mdp, settings, seed, _ in plans]
    for (where, mdp, _, _, theirs), run, simulation in zip(plans, runs, simulate_remote_runs(runs), strict=True):
        optimal, mine, agent = value_iteration(mdp), late_mean_utility(simulation), run.agent
        tolerance = LEARNING_TOLERANCE[where]
        expect(
            mine >= theirs - tolerance,
            (
                f"ParameterizedQLearning with epsilon 0.4 and learning rate 0.1 earned a mean utility of {mine:.3f} "
                "over "
                f"trials {LEARNING_TRIALS // 2 + 1}-{LEARNING_TRIALS} in {where}; the reference earns {theirs:.3f} "
                f"(V*(1) = {optimal.values[1]:.3f}); more than {tolerance} below it means the agent is not "
                "learning"
            ),
        )
        chosen = agent.calls("pi", [(s,) for s in WHERE_TOWNS_DIFFER], returns=AN_ACTION)
        greedy = {s: str(a) for s, a in zip(WHERE_TOWNS_DIFFER, chosen, strict=True)}
        best = {s: optimal.policy[s] for s in WHERE_TOWNS_DIFFER}
        expect(
            greedy == best,
            f"after {LEARNING_TRIALS} trials in {where} the greedy policy of your ParameterizedQLearning is "
            f"{greedy} where the towns differ; that town's pi* is {best} there (an agent learns the best policy "
            "from the rewards it gets, and the best policy differs between towns)",
        )
        for state, action in greedy.items():
            explored = agent.calls(
                "get_action", [(state,)] * EXPLORATION_CALLS, returns=valid_action(mdp.actions(state))
            )
            p = 1 - 0.4 + 0.4 / len(mdp.actions(state))
            expect_frequency(
                explored,
                EXPLORATION_CALLS,
                action,
                p,
                lambda count, lo, hi: (
                    f"after {LEARNING_TRIALS} trials in {where}, get_action({state}) chose the greedy action "
                    f"{action!r} "
                    f"{count} times in {EXPLORATION_CALLS} calls; a ParameterizedQLearning built with epsilon 0.4 "
                    "still "
                    f"explores while it learns and chooses it with probability {p:g}, so between {lo} and {hi} times "
                    "is "
                    "expected"
                ),
            )
