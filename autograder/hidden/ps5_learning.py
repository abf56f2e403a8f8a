"""ps5's learning part: the agent on CartPole and on CartPole with its two actions switched.

The two towns have the same states, rewards and seeding; only the meaning of the actions
differs (0 pushes left in one, right in the other). In each, with the same agent and
environment seeds, the agent must (a) earn, over the last LATE episodes, about what the
reference earns, and (b) earn at least GAIN more per episode there than over its first EARLY
episodes: its episodes must get longer as it learns. In both towns in one of ATTEMPTS
attempts, each with fresh seeds (the same in both towns).

Miss rate against a fixed controller (the notebook's `balancing_controller` and its mirror
1 - controller): 0, whatever the seeds. Where it balances, every episode of the capped
CartPole lasts exactly MAX_STEPS steps, so its gain (b) is exactly 0; where it does not, its
episodes are short from first to last (the controller lasts 8 to 10 steps in the switched
town in 10,000 measured episodes, its mirror likewise in CartPole, and 8 to 10 steps
cannot gain GAIN). Any agent whose choices are one fixed function of the state gets no
longer episodes as it goes, so it fails (b) but for its episodes' own noise. For an agent
that ignores its feedback and samples from a fixed policy the miss rate is small, not 0:
the uniform policy's gain has mean 0 and a standard deviation of 3.9 (400 runs per town),
1 run in 400 per town reached GAIN (at most 11.4), so it passes (b) in both towns of an
attempt about 6e-6 of the time, in one of 5 attempts about 3e-5, before (a) (its late mean,
22, must be within LATE_TOLERANCE of the reference's, 73 on average).
"""

from __future__ import annotations

import random
import statistics
from functools import partial

from ..replies import ANYTHING, FINITE_NUMBER, canonical, list_of, valid_action
from ..session import Session
from .common import Failed, expect

CLASS = "BatchPolicyGradient"
MAX_STEPS = 100  # the episode cap: the towns are CartPole-v1 with max_episode_steps=MAX_STEPS
BATCH = 8
EPISODES = 96  # 12 batches of BATCH
EARLY, LATE = 16, 24  # the first two batches, the last three
SETTINGS = dict(
    hidden=32, batch_size=BATCH, discount=0.99, policy_lr=0.03, value_lr=0.03, baseline=True, normalize=True
)
TOWNS = ("CartPole with its actions switched (0 pushes right)", "CartPole")
# Measured in-process on the reference against itself (its class, these settings, played
# by _hidden_ps5_play as the grader plays it): 100 environment seeds per town, two agent
# seeds each (the same two in both towns), 400 runs. Per run, the mean length of the first
# EARLY episodes is 24.1 (sd 4.7, at most 38.7), of the last LATE 73.0 (sd 14.1, at least
# 23.1), the gain between them 48.9 (sd 13.0, at least 9.5); the late means of a pair (one
# environment seed, two agent seeds) differ with a standard deviation of 19.1 (switched
# town) and 19.7 (CartPole), by 48.8 at most. The runs are that noisy because how soon a
# run learns varies; a tolerance far out in a normal tail would be wider than the learning.
# (a) The late mean may fall below the reference's (same seeds) by this much: 2.5 standard
# deviations of the pair's gap, above every gap measured. It catches an agent that learns
# far more slowly than the reference (or unlearns: the policy loss with the wrong sign);
# against one that does not learn at all, (b) is the sharper check.
LATE_TOLERANCE = 50.0
# (b) The late mean must exceed the agent's own early mean by this much: 3.0 standard
# deviations of the reference's gain below its mean (one of 400 runs was below 10: 9.5).
# Where a fixed controller balances, every capped episode lasts MAX_STEPS steps: gain 0.
GAIN = 10.0
assert GAIN > 0
# Attempts, each with fresh seeds (the same in both towns), of which one must pass (a) and
# (b) in both towns. Played against a pair as student and reference both ways (200 attempts),
# an attempt failed once (in one town): p = 0.005, so a correct agent fails all 5 attempts
# with probability 3e-12 a grading at that rate, below 8e-9 at its 95% upper confidence
# bound (0.024: Poisson, 1 event in 200). A correct agent almost always passes the first,
# and pays for one attempt only.
ATTEMPTS = 5


# The episodes of a batch are played by one policy (the agent updates only when a batch is
# full), so they are played side by side, and so are the two towns' (each its own agent):
# at each step one round trip asks the actions of every episode still running in either
# town, and each town's batch of feedback follows, episode by episode, in the order a
# sequential run gives it. That costs a round trip per step of the longest episode of each
# batch rather than per step of every episode (measured: 5x fewer with one town). The same
# source runs in the grader (for the student) and in the reference's worker (for the
# reference, one town in one request), so both are played alike.
PLAY = f"""
def _hidden_ps5_play(act, tell, towns, simulation_seed):
    import random
    import gymnasium
    from rlcourse.environment import as_state
    from rlcourse.wrappers import SwitchedActions
    envs, seeds = [], []
    for switched in towns:
        streams = random.Random(f"ps5-learning-{{simulation_seed}}")
        made = []
        for _ in range({BATCH}):
            env = gymnasium.make("CartPole-v1", max_episode_steps={MAX_STEPS})
            made.append(SwitchedActions(env) if switched else env)
        envs.append(made)
        seeds.append([streams.getrandbits(32) for _ in made])
    lengths = [[] for _ in towns]
    for batch in range({EPISODES // BATCH}):
        states = [
            [as_state(env.reset(seed=seeds[t][i] if batch == 0 else None)[0]) for i, env in enumerate(envs[t])]
            for t in range(len(towns))
        ]
        episodes = [[[] for _ in envs[t]] for t in range(len(towns))]
        running = [(t, i) for t in range(len(towns)) for i in range(len(envs[t]))]
        while running:
            actions = act([(t, states[t][i]) for t, i in running])
            still = []
            for (t, i), action in zip(running, actions):
                observation, reward, terminated, cut_off, _ = envs[t][i].step(action)
                next_state, is_end = as_state(observation), bool(terminated or cut_off)
                episodes[t][i].append((states[t][i], action, float(reward), next_state, is_end))
                states[t][i] = next_state
                if not is_end:
                    still.append((t, i))
            running = still
        for t in range(len(towns)):
            tell(t, [step for episode in episodes[t] for step in episode])
            lengths[t] += [float(len(episode)) for episode in episodes[t]]
    return lengths
"""
exec(PLAY)  # defines _hidden_ps5_play here, from the source the reference's worker runs too

UTILITIES = list_of(EPISODES, FINITE_NUMBER)

REFERENCE_HELPERS = (
    PLAY,
    f"""
def _hidden_ps5_reference_learning(settings, switched, simulation_seed):
    agent = {CLASS}(**settings)

    def tell(town, steps):
        for step in steps:
            agent.incorporate_feedback(*step)

    act = lambda asked: [agent.get_action(state) for _, state in asked]
    return _hidden_ps5_play(act, tell, [switched], simulation_seed)[0]
""",
)

# The towns, in the order they are played and checked: the switched town first, where a
# fixed controller fails.
SWITCHED = (True, False)


def student_runs(student: Session, settings: dict, simulation_seed: int) -> list[list[float]]:
    """EPISODES episode lengths of a new student agent in each town of SWITCHED, the
    towns played side by side here through requests (the feedback of a batch travels with
    the next batch's first actions)."""
    agents = [student.new(CLASS, **settings) for _ in SWITCHED]
    waiting: list = []

    def act(asked):
        nonlocal waiting
        requests = [agents[town].request("get_action", state, returns=valid_action([0, 1])) for town, state in asked]
        answers = student.batch(waiting + requests)[len(waiting) :]
        waiting = []
        return [canonical(a, [0, 1]) for a in answers]

    def tell(town, steps):
        waiting.extend(agents[town].request("incorporate_feedback", *step, returns=ANYTHING) for step in steps)

    lengths = _hidden_ps5_play(act, tell, SWITCHED, simulation_seed)  # noqa: F821 (defined by exec(PLAY))
    if waiting:
        student.batch(waiting)
    return lengths


def check_learning(student: Session, reference: Session, rng: random.Random) -> None:
    """(a) and (b) of the module's docstring in both towns, in one of ATTEMPTS attempts."""
    failures = []
    for _ in range(ATTEMPTS):
        agent_seed, simulation_seed = rng.randrange(2**31), rng.randrange(2**31)
        settings = dict(SETTINGS, seed=agent_seed)
        try:
            references = [
                reference.memo(
                    ("learning", agent_seed, switched, simulation_seed),
                    partial(
                        reference.function,
                        "_hidden_ps5_reference_learning",
                        settings,
                        switched,
                        simulation_seed,
                        returns=UTILITIES,
                    ),
                )
                for switched in SWITCHED
            ]
            for switched, mine, theirs in zip(SWITCHED, student_runs(student, settings, simulation_seed), references):
                check_town(TOWNS[not switched], mine, theirs)
            return
        except Failed as failure:
            failures.append(str(failure))
    raise Failed(
        failures[0] + (f" (and in each of {ATTEMPTS - 1} more attempts with other seeds)" if ATTEMPTS > 1 else "")
    )


def check_town(town: str, mine: list[float], theirs: list[float]) -> None:
    early, late = statistics.fmean(mine[:EARLY]), statistics.fmean(mine[-LATE:])
    reference_late = statistics.fmean(theirs[-LATE:])
    where = (
        f"{CLASS}({', '.join(f'{k}={v}' for k, v in SETTINGS.items())}) in {town}, episodes of at most {MAX_STEPS} "
        f"steps"
    )
    expect(
        late >= reference_late - LATE_TOLERANCE,
        f"{where}: the mean length of the last {LATE} of {EPISODES} episodes is {late:.1f}; the reference agent's is "
        f"{reference_late:.1f}, and more than {LATE_TOLERANCE:g} below it means the agent learns much more slowly",
    )
    expect(
        late >= early + GAIN,
        f"{where}: the mean episode length went from {early:.1f} (first {EARLY} episodes) to {late:.1f} (last "
        f"{LATE}); a learning agent's episodes get at least {GAIN:g} steps longer (the reference's went from "
        f"{statistics.fmean(theirs[:EARLY]):.1f} to {reference_late:.1f}). A fixed controller does not get better: "
        "which way to push is only learnt from what happens",
    )
