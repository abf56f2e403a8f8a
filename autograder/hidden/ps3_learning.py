"""ps3's learning part: REINFORCE in two towns that only their fares tell apart.

The course tram and a town with other fares have the same states and actions, so an
agent cannot know which one it is in before it gets rewards, and their optimal policies
differ in state 1, where every rollout starts. In each town the agent must earn about
what the reference earns, and its pi(1) must give pi*(1) of that town a probability
above a floor. Both runs have the same agent seed, the same environment seed and as many
trials, and the towns' transitions have the same probabilities: an agent whose choices
do not depend on the rewards it was fed (a fixed controller, a hard-coded pi*) takes the
same actions, sees the same states and ends with the same pi(1) in both towns, so the
probabilities it gives the two towns' pi*(1) sum to 1 and one of them is at most 1/2,
below the floor: such an agent fails this part whatever the seed (miss rate 0).

The reference runs its trials inside its own worker (REFERENCE_HELPERS); the student's
runs in the two towns are simulated here, side by side.
"""

from __future__ import annotations

import random
from functools import partial

from rlcourse import FlakyTramMDP, value_iteration

from ..replies import ANYTHING, FINITE_NUMBER
from ..session import Agent, Session
from .common import describe_town, expect, late_mean_utility, simulate_remote_runs, tram_action_table
from .side_by_side import RemoteRun

COURSE_TOWN = FlakyTramMDP(num_locs=6, failure_prob=0.1)
# Walking dear, the tram cheap: pi*(1) is the tram here, the walk on the course tram
# (pi* agrees in every other state).
CHEAP_TRAM_TOWN = FlakyTramMDP(num_locs=6, failure_prob=0.1, walk_cost=2.0, tram_cost=0.5)
DISTINGUISHING_STATE = 1
assert len({value_iteration(town).policy[DISTINGUISHING_STATE] for town in (COURSE_TOWN, CHEAP_TRAM_TOWN)}) == 2

# One run per town, with the lecture's learning rate, of as many trials as the reference
# needs to favour pi*(1) clearly (the course tram teaches slowly: a walk saves 1.22 in
# state 1 on utilities near -5.5, and REINFORCE has no baseline); the utilities compared
# are those of the second half of the run. Measured in-process on the reference (its
# cells of the solution notebook, executed): with 600 trials, 5 of 300 runs on the course
# tram and 1 of 150 in the other town ended below the floor below; with 1200, the course
# tram's lowest of 102 runs was 0.78. The two runs take 3000 trials, the part's 4 runs of
# 600 on one tram took 2400.
LEARNING_TRIALS = 1500
TOWNS = (COURSE_TOWN, CHEAP_TRAM_TOWN)
LEARNING_RATE = 0.01
LEARNING_MAX_STEPS = 500

# The measurements below: the reference against itself, in pairs of runs that share an
# environment seed and have different agent seeds (what a correct student with other
# random calls is to the reference), 75 pairs per town (150 runs), in-process.
#
# How far below the reference's late mean utility the agent's may fall, in each town.
# The difference within a pair has a standard deviation of 0.116 on the course tram and
# 0.086 in the other town; the worst seen was -0.36 and -0.46. 1.0 is more than 8.6
# standard deviations and twice the worst difference seen: under the normal approximation
# a correct agent falls below it with probability below 1e-17 per town. The reference
# earns -4.47 and -3.31 on average (V*(1) = -4.22 and -3.11); an agent that does not
# learn earns -5.49 on the course tram, about 1.0 below, so the floor below is what shows
# learning.
UTILITY_TOLERANCE = 1.0
# The probability the agent's pi(1) must give pi*(1), in each town. On the same runs the
# reference's logit of that probability has mean 3.44 and standard deviation 0.53 on the
# course tram (lowest probability seen 0.874 of 150 runs), mean 3.74 and standard
# deviation 0.41 in the other town (lowest 0.944). 0.6 (a logit of 0.41) is 5.7 and 8.2
# standard deviations below: under the normal approximation of the logit, a correct agent
# falls below it with probability 5e-9 per grading.
# Miss rates: 0 for every agent whose pi(1) does not depend on its rewards (see the
# module's docstring: 0.6 > 1/2). Against the nearest plausible bugs that do learn
# something, measured in-process on the same settings: with the loss's sign flipped, pi(1)
# gives the course tram's pi*(1) at most 0.051 in 10 runs (and the agent earns at most
# -6.24 there, 1.77 below the reference's mean); imitating its own rollouts (no utility)
# reaches the floor in 4 and 2 of 20 runs, but earns at most -5.64 in the other town,
# 2.3 below the reference's mean. Neither passed this part in any measured run (a miss
# rate measured only as 0 of 10 and 0 of 20); both are bugs the feedback part fails
# exactly (its scripts differ from the reference under every seed).
POLICY_FLOOR = 0.6


def town_name(town: FlakyTramMDP) -> str:
    return "the course tram" if town is COURSE_TOWN else describe_town(town)


# The reference runs its learning trials inside its own worker, in one request: the same
# calls in the same order as the grader's simulation of the student's, so the same numbers
# (a test checks it), where driving them from the grader took thousands of round trips at
# the start of every grading process.
REFERENCE_HELPERS = (
    f"""
def _hidden_ps3_reference_learning(settings, walk_cost, tram_cost, simulation_seed, trials={LEARNING_TRIALS}):
    import statistics
    from rlcourse import FlakyTramMDP, simulate
    town = FlakyTramMDP(num_locs={COURSE_TOWN.num_locs!r}, failure_prob={COURSE_TOWN.failure_prob!r},
                        walk_cost=walk_cost, tram_cost=tram_cost)
    run = simulate(town, Reinforce(**settings), trials, seed=simulation_seed, max_steps={LEARNING_MAX_STEPS})
    return statistics.fmean(run.utilities[trials // 2:])
""",
)
assert all(town.num_locs == COURSE_TOWN.num_locs and town.failure_prob == COURSE_TOWN.failure_prob for town in TOWNS)


def learning_settings(town: FlakyTramMDP, agent_seed: int) -> dict:
    """A Reinforce agent's settings in `town`, with the lecture's learning rate."""
    return dict(
        actions=tram_action_table(town),
        states=town.states(),
        discount=town.discount(),
        learning_rate=LEARNING_RATE,
        seed=agent_seed,
    )


def learning_run(
    session: Session, town: FlakyTramMDP, agent_seed: int, simulation_seed: int, trials: int = LEARNING_TRIALS
) -> RemoteRun:
    """`trials` trials of a new Reinforce agent in `town`, simulated here (see side_by_side)."""
    agent = session.new("Reinforce", **learning_settings(town, agent_seed))
    return RemoteRun(agent, town, trials, simulation_seed, "Reinforce", LEARNING_MAX_STEPS)


def reference_late_utility(
    reference: Session, town: FlakyTramMDP, agent_seed: int, simulation_seed: int, trials: int = LEARNING_TRIALS
) -> float:
    """The reference's mean utility over the second half of `trials` trials in `town`,
    computed inside its worker (REFERENCE_HELPERS)."""
    arguments = (learning_settings(town, agent_seed), town.walk_cost, town.tram_cost, simulation_seed, trials)
    return reference.function("_hidden_ps3_reference_learning", *arguments, returns=FINITE_NUMBER)


def probability_of_best(agent: Agent, town: FlakyTramMDP, as_probabilities) -> float:
    """The probability the agent's pi(DISTINGUISHING_STATE) gives that town's pi* action
    (pi's entries normalised by their sum, so only their proportions count)."""
    state = DISTINGUISHING_STATE
    valid = town.actions(state)
    probabilities = as_probabilities(agent.call("pi", state, returns=ANYTHING), state, valid)
    total = sum(probabilities)
    expect(
        total > 0 and min(probabilities) >= 0,
        f"after learning on {town_name(town)}, pi({state}) = "
        f"{probabilities} is not a probability distribution over {valid}",
    )
    return probabilities[valid.index(value_iteration(town).policy[state])] / total


def check_learning(student: Session, reference: Session, rng: random.Random, as_probabilities) -> None:
    """In each town, with learning rate 0.01, the agent earns about what the reference
    earns over the second half of its trials, and its pi(1) favours that town's pi*(1)."""
    agent_seed, simulation_seed = rng.randrange(2**31), rng.randrange(2**31)
    references = [
        reference.memo(
            ("learning", repr(town), agent_seed, simulation_seed),
            partial(reference_late_utility, reference, town, agent_seed, simulation_seed),
        )
        for town in TOWNS
    ]
    # The student's runs in the two towns are stepped side by side: one round trip a step.
    runs = [learning_run(student, town, agent_seed, simulation_seed) for town in TOWNS]
    simulations = simulate_remote_runs(runs)
    for town, theirs, run, simulation in zip(TOWNS, references, runs, simulations, strict=True):
        mine, agent = late_mean_utility(simulation), run.agent
        where = f"Reinforce with learning rate {LEARNING_RATE} for {LEARNING_TRIALS} trials on {town_name(town)}"
        optimal = value_iteration(town)
        expect(
            mine >= theirs - UTILITY_TOLERANCE,
            (
                f"{where} earned a mean utility of {mine:.3f} over trials "
                f"{LEARNING_TRIALS // 2 + 1}-{LEARNING_TRIALS}; "
                f"the reference earns {theirs:.3f} (V*(1) = {optimal.values[1]:.3f}); more than {UTILITY_TOLERANCE} "
                "below it means the agent is not learning"
            ),
        )
        best = optimal.policy[DISTINGUISHING_STATE]
        p = probability_of_best(agent, town, as_probabilities)
        expect(
            p >= POLICY_FLOOR,
            (
                f"{where}: pi({DISTINGUISHING_STATE}) gives {best!r}, the best action there, a probability of {p:.3f}; "
                f"a learning agent gives it more than {POLICY_FLOOR} (its rewards make {best!r} the better choice in "
                f"state {DISTINGUISHING_STATE} in this town), so the agent is not learning from its rewards"
            ),
        )
