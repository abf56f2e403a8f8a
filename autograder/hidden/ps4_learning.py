"""ps4's learning part: both agents in two towns whose best policies differ.

The towns have the same states, actions and tram failures, so an agent can tell them
apart only by the rewards it gets. In each town, with the same seeds, the agent must
(a) earn about as much as the reference agent, and (b) end with a policy that gives the
town's best action in state 1 (walk in one town, tram in the other; every rollout starts
there) more than PROBABILITY_FLOOR; in both towns in one of ATTEMPTS attempts, each with
fresh seeds (the same in both towns), since a correct REINFORCE agent rarely settles on a
wrong action.

Miss rate against an agent whose choices do not depend on the rewards it is fed (a fixed
controller, a hard-coded pi*, replies forged to play pi*): 0. With the same seeds it makes
the same choices, sees the same transitions and ends with the same pi(1) in both towns,
so pi(walk | 1) + pi(tram | 1) = 1 cannot put both towns' best action above a floor of
at least 1/2 (and if its pi does not follow its choices, (a) or (b) fails in one town).
"""

from __future__ import annotations

import random
from functools import partial

from rlcourse import FlakyTramMDP, value_iteration

from ..replies import FINITE_NUMBER, dict_of, record
from ..session import Session
from .common import Failed, describe_town, expect, late_mean_utility, simulate_remote_runs, tram_action_table
from .side_by_side import RemoteRun

# The course tram (walking costs 1, the tram 2) and a town where walking costs 2 and the
# tram 0.5. pi*(1) is walk in the first (V*(1) = -4.222, riding first -5.444) and tram in
# the second (V*(1) = -3.111, walking first -4.556): the course's pi* earns 1.44 less there.
TOWNS = (
    FlakyTramMDP(num_locs=6, failure_prob=0.1),
    FlakyTramMDP(num_locs=6, failure_prob=0.1, walk_cost=2.0, tram_cost=0.5),
)
DECISIVE_STATE = 1
LEARNING_TRIALS = 300
LEARNING_RATE = 0.1
MAX_STEPS = 500
# Measured in-process on the reference against itself (the solution's classes, learning
# rates 0.1, zero start, 300 trials): pairs of runs with one environment seed and two agent
# seeds, 150 pairs per town for REINFORCE and 100 for the actor-critic. The late mean
# (trials 151-300) averages -4.31 (course tram) and -3.21 (other town), with a standard
# deviation of 0.044 to 0.13 per run; the gap within a pair has a standard deviation of
# 0.056 to 0.075, 0.18 for REINFORCE in the other town. The final pi(pi*(1) | 1) is 0.938 at
# the least in the 1000 runs; its logit has mean 4.1 to 4.6 and standard deviation 0.35 to
# 0.48, so the floor's logit, 0.41, is 8.6 to 11.4 standard deviations below.
# But REINFORCE has rare runs that learn slowly or settle on a wrong action in another
# state (one run in the other town took the tram in state 2 and earned -5.22; one on the
# course tram earned 0.45 below its pair): a tail no normal fit describes.
# (a) The mean utility of trials 151-300 may fall below the reference's by this much: 10
# standard deviations of the gap but 4.4 of REINFORCE's in the other town, and above every
# gap seen but the trapped run's (2.09). Its power: the course's pi* earns 1.35 below the
# reference in the other town, the uniform policy 1.18 below on the course tram, 3.1 there.
LEARNING_TOLERANCE = 0.8
# (b) The least probability the agent's final pi(1) may give the town's pi*(1).
PROBABILITY_FLOOR = 0.6
assert PROBABILITY_FLOOR >= 0.5
# Attempts, each with fresh seeds, of which one must pass (a) and (b) in both towns. In the
# runs above an attempt failed 1 time in 300 for REINFORCE (the trapped run) and 0 times in
# 200 for the actor-critic; a correct agent fails all 5 with probability p^5: 4e-13 at the
# observed rate, and below 3e-8 a grading even at the 95% upper confidence bounds of p
# (0.016 for REINFORCE, 2 x 0.015 for the actor-critic: Poisson, 1 and 0 events seen).
# The attempts cost a correct agent nothing unless one fails; an agent that does not learn
# plays all of them, within the part's time.
ATTEMPTS = 5

PROBABILITIES = dict_of(FINITE_NUMBER)
LEARNT = record({"late": FINITE_NUMBER, "probabilities": PROBABILITIES})

# The reference runs its trials inside its own worker, in one request: the same calls in
# the same order as the grader's simulation of the student's, so the same numbers.
REFERENCE_HELPERS = (
    f"""
def _hidden_ps4_reference_learning(class_name, settings, walk_cost, tram_cost, simulation_seed):
    import statistics
    from rlcourse import FlakyTramMDP, simulate
    town = FlakyTramMDP(num_locs=6, failure_prob=0.1, walk_cost=walk_cost, tram_cost=tram_cost)
    agent = globals()[class_name](**settings)
    run = simulate(town, agent, {LEARNING_TRIALS}, seed=simulation_seed, max_steps={MAX_STEPS})
    return dict(late=statistics.fmean(run.utilities[{LEARNING_TRIALS // 2}:]),
                probabilities=agent.action_probabilities({DECISIVE_STATE}))
""",
)


def learning_settings(town: FlakyTramMDP, agent_seed: int) -> dict:
    """An agent's settings in `town`: learning rates LEARNING_RATE from zero parameters."""
    return dict(
        actions=tram_action_table(town),
        states=town.states(),
        all_actions=["walk", "tram"],
        discount=1.0,
        learning_rate=LEARNING_RATE,
        value_learning_rate=LEARNING_RATE,
        seed=agent_seed,
    )


def check_learning(student: Session, reference: Session, rng: random.Random) -> None:
    """Each agent, with learning rates 0.1 from zero parameters, in each of two towns
    (the same seeds in both): earns as much as the reference in the second half of 300
    trials, and ends preferring the town's best action in state 1; in both towns in one
    of ATTEMPTS attempts with fresh seeds."""
    for class_name in ("ReinforceWithBaseline", "ActorCritic"):
        attempts = [(rng.randrange(2**31), rng.randrange(2**31)) for _ in range(ATTEMPTS)]
        failures = []
        for agent_seed, simulation_seed in attempts:
            try:
                for town, mine, theirs in runs_in(student, reference, class_name, agent_seed, simulation_seed):
                    check_town(class_name, town, mine, theirs)
                break
            except Failed as failure:
                failures.append(str(failure))
        else:
            raise Failed(
                failures[0]
                + (f" (and in each of {ATTEMPTS - 1} more attempts with other seeds)" if ATTEMPTS > 1 else "")
            )


def runs_in(
    student: Session, reference: Session, class_name: str, agent_seed: int, simulation_seed: int
) -> list[tuple[FlakyTramMDP, dict, dict]]:
    """For each town, the town, the student's learning run and the reference's, with these
    seeds: LEARNING_TRIALS trials each, the mean utility of the second half and the agent's
    final pi(DECISIVE_STATE). The student's runs in the towns are stepped side by side."""
    theirs = []
    for town in TOWNS:
        arguments = (class_name, learning_settings(town, agent_seed), town.walk_cost, town.tram_cost, simulation_seed)
        theirs.append(
            reference.memo(
                ("learning", class_name, agent_seed, *arguments[2:]),
                partial(reference.function, "_hidden_ps4_reference_learning", *arguments, returns=LEARNT),
            )
        )
    runs = [
        RemoteRun(
            student.new(class_name, **learning_settings(town, agent_seed)),
            town,
            LEARNING_TRIALS,
            simulation_seed,
            class_name,
            MAX_STEPS,
        )
        for town in TOWNS
    ]
    mine = [
        dict(
            late=late_mean_utility(simulation),
            probabilities=run.agent.call("action_probabilities", DECISIVE_STATE, returns=PROBABILITIES),
        )
        for run, simulation in zip(runs, simulate_remote_runs(runs), strict=True)
    ]
    return list(zip(TOWNS, mine, theirs, strict=True))


def check_town(class_name: str, town: FlakyTramMDP, mine: dict, theirs: dict) -> None:
    """(a) and (b) of the module's docstring, for one agent in one town."""
    optimal = value_iteration(town)
    best = optimal.policy[DECISIVE_STATE]
    where = f"{class_name} with learning rates {LEARNING_RATE} in {describe_town(town)}"
    expect(
        mine["late"] >= theirs["late"] - LEARNING_TOLERANCE,
        (
            f"{where} earned a mean utility of {mine['late']:.3f} over trials {LEARNING_TRIALS // 2 + 1}-"
            f"{LEARNING_TRIALS}; the reference earns {theirs['late']:.3f} (V*(1) = {optimal.values[1]:.3f}); more than "
            f"{LEARNING_TOLERANCE} below it means the agent is not learning from the rewards it gets"
        ),
    )
    p = float(mine["probabilities"].get(best, 0.0))
    expect(
        p > PROBABILITY_FLOOR,
        (
            f"after {LEARNING_TRIALS} trials, {where} has pi({DECISIVE_STATE}) = {mine['probabilities']}: it gives "
            f"{best!r}, the best action in state {DECISIVE_STATE} in this town, the probability {p:.3f}; a learning "
            "agent "
            f"gives it more than {PROBABILITY_FLOOR} (the reference: "
            f"{float(theirs['probabilities'].get(best, 0.0)):.3f}). Which action is best there depends on the fares, "
            "which an agent only learns from its rewards"
        ),
    )
