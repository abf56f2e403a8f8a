"""Run an agent in an MDP: the loop that connects `get_action` and `incorporate_feedback`.

Each trial is one rollout from the start state to an end state. Its utility is
the discounted sum of rewards, r_1 + gamma r_2 + gamma^2 r_3 + ...; the value of
the agent is the mean utility over the trials.

`simulate` runs the loop with an agent. `rollouts` is the environment's half of the same
loop, which asks for the agent's calls instead of making them: for a program that steps
many runs at once (the course's grader does).
"""

from __future__ import annotations

import random
import warnings
from typing import Generator, NamedTuple

from tqdm.auto import tqdm

from .mdp import MDP, Action, State, Step
from .rl import RLAlgorithm


class Transition(NamedTuple):
    """One step of a rollout, as the agent is told about it."""

    state: State
    action: Action
    reward: float
    next_state: State
    is_end: bool


class Simulation(NamedTuple):
    """What `simulate` returns.

    utilities: the utility of each trial, in order.
    mean_utility: their mean, the estimated value of the agent.
    truncated: for each trial, whether it was cut off at `max_steps`.
    traces: with `trace=True`, the transitions of each trial; otherwise None.
    """

    utilities: list[float]
    mean_utility: float
    truncated: list[bool]
    traces: list[list[Transition]] | None


def sample_successor(steps: list[Step], rng: random.Random) -> Step:
    """Draw one of `steps` with its probability."""
    u = rng.random()
    total = 0.0
    for step in steps:
        total += step.prob
        if u < total:
            return step
    return steps[-1]  # u fell in the rounding gap at the top of [0, 1)


def check_num_trials(num_trials: int) -> None:
    """Raise a ValueError unless `num_trials` is a positive int (a bool is not one)."""
    if isinstance(num_trials, bool) or not isinstance(num_trials, int) or num_trials < 1:
        raise ValueError(f"num_trials must be a positive integer, got {num_trials!r}")


def simulate(
    mdp: MDP,
    rl: RLAlgorithm,
    num_trials: int = 10,
    *,
    seed: int | None = None,
    max_steps: int = 1000,
    truncate: bool = False,
    progress: bool = False,
    trace: bool = False,
) -> Simulation:
    """Run `num_trials` rollouts of `rl` in `mdp` and return their utilities.

    seed: fixes the environment's randomness (the agent has its own seed).
    max_steps: the longest a rollout may run. A rollout that reaches it raises a
        RuntimeError, or with `truncate=True` is cut off there, counted with the
        utility collected so far and flagged in `truncated` (with a warning).
    progress: show a progress bar with the running mean utility.
    trace: also return every transition of every rollout.
    """
    run = rollouts(mdp, num_trials, seed=seed, max_steps=max_steps, truncate=truncate, progress=progress, trace=trace)
    answer = None
    try:
        while True:
            method, argument = run.send(answer)
            if method == "get_action":
                answer = rl.get_action(argument)
            else:
                answer = rl.incorporate_feedback(*argument)
    except StopIteration as finished:
        simulation = finished.value
    if any(simulation.truncated):
        warnings.warn(
            f"{sum(simulation.truncated)} of {num_trials} rollouts were cut off at max_steps={max_steps}; "
            "their utilities are partial",
            stacklevel=2,
        )
    return simulation


def rollouts(
    mdp: MDP,
    num_trials: int,
    *,
    seed: int | None = None,
    max_steps: int = 1000,
    truncate: bool = False,
    progress: bool = False,
    trace: bool = False,
) -> Generator[tuple[str, object], object, Simulation]:
    """The environment's side of `simulate` (the same arguments, the same Simulation),
    as a generator that asks for the agent's two calls instead of making them.

    It yields ("get_action", state) and must then be sent the action; it yields
    ("incorporate_feedback", transition) and must then be sent anything (the answer is
    ignored); it returns the Simulation. `simulate` answers it with an agent. A driver that
    steps several runs side by side, as the grader does, answers many of them at once.
    """
    check_num_trials(num_trials)
    if not isinstance(max_steps, int) or max_steps < 1:
        raise ValueError(f"max_steps must be a positive integer, got {max_steps!r}")
    # The environment's own stream: an agent seeded with the same number as
    # `random.Random(seed)` must not draw the very numbers that decide the transitions.
    rng = random.Random(None if seed is None else f"simulate-{seed}")
    gamma = mdp.discount()
    utilities, truncated, traces = [], [], []
    bar = tqdm(range(num_trials), desc="simulate", unit="trial", disable=not progress)
    for trial in bar:
        state = mdp.start_state()
        utility, discount, steps = 0.0, 1.0, []
        for _ in range(max_steps):
            if mdp.is_end(state):
                break
            action = yield "get_action", state
            mdp.check_action(state, action)
            step = sample_successor(mdp.successors(state, action), rng)
            transition = Transition(state, action, step.reward, step.state, mdp.is_end(step.state))
            yield "incorporate_feedback", transition
            steps.append(transition)
            utility += discount * step.reward
            discount *= gamma
            state = step.state
        cut_off = not mdp.is_end(state)
        if cut_off and not truncate:
            raise RuntimeError(
                f"trial {trial} did not reach an end state within max_steps={max_steps} steps "
                f"(it is in state {state!r}); raise max_steps, or pass truncate=True to cut such rollouts off"
            )
        utilities.append(utility)
        truncated.append(cut_off)
        if trace:
            traces.append(steps)
        if progress:
            bar.set_postfix(mean_utility=f"{sum(utilities) / len(utilities):.3f}")
    return Simulation(utilities, sum(utilities) / num_trials, truncated, traces if trace else None)
