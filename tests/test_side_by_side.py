"""Runs stepped side by side: each agent answers exactly what it answers run alone, in a round trip a step.

A part's independent runs share their round trips to the student's worker. These tests
check, in this process (a KernelSession performs the worker's own operations), that this
changes nothing a hidden test sees: each run's Simulation and each agent's calls are those
of `rlcourse.simulate` running the agent alone, and that it costs one round trip per step
of the longest run (and one for the last feedback).
"""

from __future__ import annotations

import pytest

from autograder.hidden.common import Failed, simulate_remote_runs, tram_action_table
from autograder.hidden.side_by_side import RemoteRun, simulate_side_by_side
from autograder.replies import ANYTHING
from autograder.session import KernelSession
from rlcourse import FlakyTramMDP, simulate

# A learner that draws from its own generator and records every call it gets.
LEARNER = """
import random

class Learner:
    def __init__(self, actions, seed):
        self.actions, self.rng, self.q, self.calls = actions, random.Random(seed), {}, []

    def get_action(self, state):
        self.calls.append(("get_action", state))
        options = self.actions(state)
        if self.rng.random() < 0.3:
            return self.rng.choice(options)
        return max(options, key=lambda action: self.q.get((state, action), 0.0))

    def incorporate_feedback(self, state, action, reward, next_state, is_end):
        self.calls.append(("incorporate_feedback", state, action, reward, next_state, is_end))
        old = self.q.get((state, action), 0.0)
        self.q[state, action] = old + 0.2 * (reward - old)
"""

TOWNS = [
    FlakyTramMDP(num_locs=6, failure_prob=0.1),
    FlakyTramMDP(num_locs=6, failure_prob=0.1, walk_cost=2.0, tram_cost=0.5),
    FlakyTramMDP(num_locs=9, failure_prob=0.3),
]


class CountingSession(KernelSession):
    """A KernelSession that counts its round trips."""

    def __init__(self, namespace: dict):
        super().__init__(namespace)
        self.round_trips = 0

    def _request(self, op: dict):
        self.round_trips += 1
        return super()._request(op)


def learner_class():
    namespace: dict = {}
    exec(LEARNER, namespace)
    return namespace["Learner"]


def test_runs_side_by_side_are_the_runs_alone():
    """Three runs of different lengths in different towns, stepped side by side: each
    Simulation (traces included) and each agent's sequence of calls equal those of
    rlcourse.simulate with the same agent alone, and the batches number one per step of
    the longest run, plus the last feedback's."""
    session = CountingSession({})
    exec(LEARNER, session.operations.namespace)
    trials = [30, 50, 40]
    agents = [session.new("Learner", actions=tram_action_table(town), seed=7 + i) for i, town in enumerate(TOWNS)]
    runs = [
        RemoteRun(agent, town, trials[i], 100 + i, "Learner", trace=True)
        for i, (agent, town) in enumerate(zip(agents, TOWNS))
    ]
    before = session.round_trips
    simulations = simulate_side_by_side(runs)
    batches = session.round_trips - before

    steps = []
    for i, (town, run, simulation) in enumerate(zip(TOWNS, runs, simulations, strict=True)):
        alone = learner_class()(town.actions, 7 + i)
        expected = simulate(town, alone, trials[i], seed=100 + i, max_steps=500, trace=True)
        assert simulation == expected
        calls = run.agent.get("calls", returns=ANYTHING)
        assert [tuple(call) for call in calls] == alone.calls
        steps.append(sum(len(trace) for trace in expected.traces))
    assert batches == max(steps) + 1


def test_a_run_that_cannot_go_on_fails_the_part_naming_its_agent_and_town():
    """A rollout past its max_steps fails the part with rlcourse's message, the run's
    agent and its town, whichever of the runs side by side it is."""
    session = KernelSession({})
    exec(LEARNER, session.operations.namespace)
    runs = [
        RemoteRun(session.new("Learner", actions=tram_action_table(town), seed=1), town, 20, 5, name, max_steps=steps)
        for town, name, steps in ((TOWNS[0], "Steady", 500), (TOWNS[2], "Slow", 2))
    ]
    with pytest.raises(Failed, match=r"^Slow in the tram town where walking costs 1 and the tram 2: trial 0 did not"):
        simulate_remote_runs(runs)


def test_runs_side_by_side_need_one_session():
    """Agents of two sessions cannot share a batch: that is the caller's error."""
    agents = []
    for _ in range(2):
        session = KernelSession({})
        exec(LEARNER, session.operations.namespace)
        agents.append(session.new("Learner", actions=tram_action_table(TOWNS[0]), seed=1))
    with pytest.raises(ValueError, match="one session"):
        simulate_side_by_side([RemoteRun(agent, TOWNS[0], 1, 0, "Learner") for agent in agents])
