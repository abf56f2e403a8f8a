"""Runs of remote agents, simulated in the grader and stepped side by side.

The environment stays in the grader (`rlcourse.simulate.rollouts`, the loop `simulate`
runs): the agent never sees the MDP's parameters or what comes next, and every utility
is computed here. Each step asks the agent for an action, and every ask is a round trip
to the agent's worker, which costs more than the agent's own arithmetic for a step. The
runs of a part are independent (each its own agent, environment and seeds), so they are
stepped side by side: one round trip carries, for every run still going, its feedback
since its last action and its next `get_action`. A run's requests keep their order, so
each agent answers exactly what it would answer run alone.

Feedback has no answer, so it waits and travels with the next round trip (or one last
batch after the runs end): an error in feedback surfaces at the next call, within the
same part. Every reply is checked against its request before the simulation sees it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

from rlcourse.mdp import MDP
from rlcourse.simulate import Simulation, rollouts

from ..replies import ANYTHING, canonical, valid_action
from ..session import Agent, Request


@dataclass(frozen=True)
class RemoteRun:
    """`trials` trials of `agent` in `town`, with the environment seeded by `simulation_seed`.

    what: the agent as a message names it ("Reinforce");
    max_steps: the longest a rollout may run (a longer one is an error of the run);
    trace: whether the Simulation keeps every transition.
    """

    agent: Agent
    town: MDP
    trials: int
    simulation_seed: int
    what: str
    max_steps: int = 500
    trace: bool = False


class RunError(Exception):
    """Run `index` could not go on (an invalid action, or a rollout past max_steps); the
    message is rlcourse's."""

    def __init__(self, index: int, message: str):
        super().__init__(message)
        self.index = index


def simulate_side_by_side(runs: Sequence[RemoteRun]) -> list[Simulation]:
    """The Simulation of each run, in order, the runs stepped side by side (see above).

    All runs' agents live in one session, so that one batch can reach them. Raises
    RunError for a run that cannot go on, and what `Session.batch` raises (BadReply for
    a reply its request refuses, WorkerError for the worker's failures).
    """
    if not runs:
        return []
    session = runs[0].agent.session
    if any(run.agent.session is not session for run in runs):
        raise ValueError("runs stepped side by side must have their agents in one session")
    environments = [
        rollouts(run.town, run.trials, seed=run.simulation_seed, max_steps=run.max_steps, trace=run.trace)
        for run in runs
    ]
    results: list[Simulation | None] = [None] * len(runs)
    actions: list = [None] * len(runs)  # what each run's environment is sent next
    waiting: list[Request] = []  # feedback not yet sent, each run's in its order
    while True:
        asked = []  # (run index, the actions valid where it asks, its get_action request)
        for index, (run, environment) in enumerate(zip(runs, environments)):
            if results[index] is not None:
                continue
            try:
                method, argument = environment.send(actions[index])
                while method == "incorporate_feedback":
                    waiting.append(run.agent.request("incorporate_feedback", *argument, returns=ANYTHING))
                    method, argument = environment.send(None)
            except StopIteration as finished:
                results[index] = finished.value
                continue
            except (ValueError, RuntimeError) as error:  # an invalid action, or a rollout that never ends
                raise RunError(index, str(error)) from None
            valid = run.town.actions(argument)
            asked.append((index, valid, run.agent.request("get_action", argument, returns=valid_action(valid))))
        if not asked:
            break
        replies = session.batch(waiting + [request for _, _, request in asked])[len(waiting) :]
        waiting = []
        for (index, valid, _), action in zip(asked, replies):
            actions[index] = canonical(action, valid)
    if waiting:
        session.batch(waiting)
    return results
