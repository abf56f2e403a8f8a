"""ps4's learning part: both agents in two towns whose best policies differ.

The towns have the same states, actions and tram failures, so an agent can tell them
apart only by the rewards it gets. In each town, with the same seeds, the agent must
(a) earn about as much as the reference agent, and (b) end with a policy that gives the
town's best action in state 1 (walk in one town, tram in the other; every rollout starts
there) more than PROBABILITY_FLOOR.

Miss rate against an agent whose choices do not depend on the rewards it is fed (a fixed
controller, a hard-coded pi*, replies forged to play pi*): 0. With the same seeds it makes
the same choices, sees the same transitions and ends with the same pi(1) in both towns,
so pi(walk | 1) + pi(tram | 1) = 1 cannot put both towns' best action above a floor of
at least 1/2 (and if its pi does not follow its choices, (a) or (b) fails in one town).
"""

from __future__ import annotations

import random
import statistics

from rlcourse import FlakyTramMDP, simulate, value_iteration

from ..replies import FINITE_NUMBER, dict_of, record
from ..session import RemoteAgent, Session
from .common import Failed, expect, tram_action_table

# The course tram (walking costs 1, the tram 2) and a town where walking costs 2 and the
# tram 0.5. pi*(1) is walk in the first (V*(1) = -4.222, riding first -5.444) and tram in
# the second (V*(1) = -3.111, walking first -4.556): the course's pi* earns 1.44 less there.
TOWNS = (FlakyTramMDP(num_locs=6, failure_prob=0.1),
         FlakyTramMDP(num_locs=6, failure_prob=0.1, walk_cost=2.0, tram_cost=0.5))
DECISIVE_STATE = 1
LEARNING_TRIALS = 300
LEARNING_RATE = 0.1
MAX_STEPS = 500
# (a) The mean utility of trials 151-300 may fall below the reference's by this much.
LEARNING_TOLERANCE = 0.4
# (b) The least probability the agent's final pi(1) may give the town's pi*(1).
PROBABILITY_FLOOR = 0.6
assert PROBABILITY_FLOOR >= 0.5

PROBABILITIES = dict_of(FINITE_NUMBER)
LEARNT = record({"late": FINITE_NUMBER, "probabilities": PROBABILITIES})

# The reference runs its trials inside its own worker, in one request: the same calls in
# the same order as the grader's simulation of a RemoteAgent, so the same numbers.
REFERENCE_HELPERS = (f"""
def _hidden_ps4_reference_learning(class_name, settings, walk_cost, tram_cost, simulation_seed):
    import statistics
    from rlcourse import FlakyTramMDP, simulate
    town = FlakyTramMDP(num_locs=6, failure_prob=0.1, walk_cost=walk_cost, tram_cost=tram_cost)
    agent = globals()[class_name](**settings)
    run = simulate(town, agent, {LEARNING_TRIALS}, seed=simulation_seed, max_steps={MAX_STEPS})
    return dict(late=statistics.fmean(run.utilities[{LEARNING_TRIALS // 2}:]),
                probabilities=agent.action_probabilities({DECISIVE_STATE}))
""",)


def describe_town(town: FlakyTramMDP) -> str:
    return f"the town where walking costs {town.walk_cost:g} and the tram {town.tram_cost:g}"


def learning_run(session: Session, class_name: str, settings: dict, town: FlakyTramMDP, simulation_seed: int) -> dict:
    """LEARNING_TRIALS trials of a new agent in `town`, simulated here through requests:
    the mean utility of the second half, and the agent's final pi(DECISIVE_STATE)."""
    agent = session.new(class_name, **settings)
    remote = RemoteAgent(agent, town.actions)
    try:
        run = simulate(town, remote, LEARNING_TRIALS, seed=simulation_seed, max_steps=MAX_STEPS)
    except (ValueError, RuntimeError) as error:  # an invalid action, or a rollout that never ends
        raise Failed(f"{class_name} in {describe_town(town)}: {error}") from None
    remote.flush()
    return dict(late=statistics.fmean(run.utilities[LEARNING_TRIALS // 2:]),
                probabilities=agent.call("action_probabilities", DECISIVE_STATE, returns=PROBABILITIES))


def check_learning(student: Session, reference: Session, rng: random.Random) -> None:
    """Each agent, with learning rates 0.1 from zero parameters, in each of two towns
    (the same seeds in both): earns as much as the reference in the second half of 300
    trials, and ends preferring the town's best action in state 1."""
    for class_name in ("ReinforceWithBaseline", "ActorCritic"):
        settings = dict(actions=tram_action_table(TOWNS[0]), states=TOWNS[0].states(), all_actions=["walk", "tram"],
                        discount=1.0, learning_rate=LEARNING_RATE, value_learning_rate=LEARNING_RATE,
                        seed=rng.randrange(2**31))
        simulation_seed = rng.randrange(2**31)
        for town in TOWNS:
            arguments = (class_name, settings, town.walk_cost, town.tram_cost, simulation_seed)
            theirs = reference.memo(("learning", *arguments[:1], settings["seed"], *arguments[2:]), lambda: (
                reference.function("_hidden_ps4_reference_learning", *arguments, returns=LEARNT)))
            mine = learning_run(student, class_name, settings, town, simulation_seed)
            check_town(class_name, town, mine, theirs)


def check_town(class_name: str, town: FlakyTramMDP, mine: dict, theirs: dict) -> None:
    """(a) and (b) of the module's docstring, for one agent in one town."""
    optimal = value_iteration(town)
    best = optimal.policy[DECISIVE_STATE]
    where = f"{class_name} with learning rates {LEARNING_RATE} in {describe_town(town)}"
    expect(mine["late"] >= theirs["late"] - LEARNING_TOLERANCE, (
        f"{where} earned a mean utility of {mine['late']:.3f} over trials {LEARNING_TRIALS // 2 + 1}-"
        f"{LEARNING_TRIALS}; the reference earns {theirs['late']:.3f} (V*(1) = {optimal.values[1]:.3f}); more than "
        f"{LEARNING_TOLERANCE} below it means the agent is not learning from the rewards it gets"
    ))
    p = float(mine["probabilities"].get(best, 0.0))
    expect(p > PROBABILITY_FLOOR, (
        f"after {LEARNING_TRIALS} trials, {where} has pi({DECISIVE_STATE}) = {mine['probabilities']}: it gives "
        f"{best!r}, the best action in state {DECISIVE_STATE} in this town, the probability {p:.3f}; a learning agent "
        f"gives it more than {PROBABILITY_FLOOR} (the reference: "
        f"{float(theirs['probabilities'].get(best, 0.0)):.3f}). Which action is best there depends on the fares, "
        "which an agent only learns from its rewards"
    ))
