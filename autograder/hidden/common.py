"""What every assignment's hidden tests share: parts, failures, frequency bounds, scripted rollouts.

The part registry, the failures a check raises, the bounds for sampled frequencies,
scripted rollouts on the flaky tram, and agents' runs simulated here (side_by_side)."""

from __future__ import annotations

import math
import random
import statistics
from dataclasses import dataclass
from typing import Callable, Sequence

from rlcourse import FlakyTramMDP, Simulation
from sandbox_worker.wire import Table

from ..replies import is_finite_number
from ..session import Session
from .side_by_side import RemoteRun, RunError, simulate_side_by_side

# A correct agent must fail a frequency check less often than this. An assignment
# makes at most a few dozen such checks, so a correct submission loses a part by bad
# luck less than once in a million gradings.
FREQUENCY_FALSE_ALARM = 1e-8

# Two numbers the student and the reference both compute by the same arithmetic
# agree to this tolerance (float32 torch models get a looser one of their own).
EXACT_TOLERANCE = 1e-6


class Failed(AssertionError):
    """A behaviour differed from what the part expects; the message says which."""


@dataclass(frozen=True)
class Part:
    """One hidden part: `check(student, reference, rng)` raises Failed or returns.

    needs: the names the submission must define for this part to be gradable; if
        one is missing the part is "missing" rather than "failed".
    seconds: the part's time limit (wall clock, all of its requests together).
    """

    check: Callable[[Session, Session, random.Random], None]
    needs: tuple[str, ...]
    seconds: float = 30.0


def expect(condition: bool, message: str) -> None:
    """Fail the part with `message` unless `condition` holds."""
    if not condition:
        raise Failed(message)


def close(a, b: float, tolerance: float = EXACT_TOLERANCE) -> bool:
    """Whether a (any real scalar: a number, a numpy scalar, a 0-d array) and b agree to
    `tolerance`, absolutely or relative to b's size."""
    return is_finite_number(a) and abs(float(a) - b) <= tolerance * max(1.0, abs(b))


def binomial_bounds(n: int, p: float, false_alarm: float = FREQUENCY_FALSE_ALARM) -> tuple[int, int]:
    """The smallest interval [lo, hi] such that a Binomial(n, p) count falls outside it
    with probability at most `false_alarm` (split evenly between the two tails).

    n must be at least 1: no count of an empty sample says anything about p, so there
    are no bounds for it (ValueError) rather than bounds that it passes.
    """
    if n < 1:
        raise ValueError(f"no bounds for a frequency over {n} samples")
    if p <= 0.0:
        return 0, 0
    if p >= 1.0:
        return n, n
    log_pmf = [
        math.lgamma(n + 1) - math.lgamma(k + 1) - math.lgamma(n - k + 1) + k * math.log(p) + (n - k) * math.log1p(-p)
        for k in range(n + 1)
    ]
    pmf = [math.exp(x) for x in log_pmf]
    lo, tail = 0, 0.0
    while lo < n and tail + pmf[lo] <= false_alarm / 2:
        tail += pmf[lo]
        lo += 1
    hi, tail = n, 0.0
    while hi > 0 and tail + pmf[hi] <= false_alarm / 2:
        tail += pmf[hi]
        hi -= 1
    return lo, hi


def expect_frequency(chosen: list, asked: int, action, p: float, message: Callable[[int, int, int], str]) -> None:
    """Fail the part unless `chosen` holds the `asked` samples the test asked for and
    `action` occurs in them as often as a Binomial(asked, p) count may (see
    binomial_bounds, which refuses asked < 1); `message(count, lo, hi)` says what was seen."""
    expect(len(chosen) == asked, f"{asked} samples were asked for, but {len(chosen)} came back")
    count = sum(a == action for a in chosen)
    lo, hi = binomial_bounds(asked, p)
    if not lo <= count <= hi:
        raise Failed(message(count, lo, hi))


def expect_same_seed_alike(
    student: Session,
    class_name: str,
    settings: dict,
    method: str,
    calls: list[tuple],
    returns,
    prepare: Callable | None = None,
) -> None:
    """Fail the part unless two agents built with the same settings (the same seed) answer
    the same `calls` of `method` alike: the rule "take all randomness from the agent's own
    generator". Both agents are built (and `prepare(agent)` run on each) before either
    answers, and the first answers every call before the second: an agent that draws from
    a generator it shares with other agents (Python's `random`, torch's or numpy's global
    one), even one it seeds in its constructor, then answers differently.

    A correct agent never fails this (no false alarm). Its miss rate is the probability
    that two independent runs of the calls agree, which each part states for its calls."""
    first, second = (student.new(class_name, **settings) for _ in range(2))
    if prepare is not None:
        prepare(first)
        prepare(second)
    answers = [agent.calls(method, calls, returns=returns) for agent in (first, second)]
    differ = next((i for i, (a, b) in enumerate(zip(*answers, strict=True)) if a != b), None)
    if differ is not None:
        shown = ", ".join(map(repr, calls[differ]))
        raise Failed(
            f"two {class_name} agents built with the same seed ({settings.get('seed')}) answered {method}({shown}) "
            f"differently (call {differ + 1} of {len(calls)}: {answers[0][differ]!r}, then {answers[1][differ]!r}); "
            "take every random number from the agent's own generator, seeded in the constructor, never from a "
            "generator other agents share"
        )


def tram_action_table(mdp: FlakyTramMDP) -> Table:
    """The valid actions of every state of `mdp` (none at the end), as the agent is told them
    (a plain-data function: the agent never sees the MDP)."""
    return Table({s: mdp.actions(s) for s in mdp.states()})


def state_action_pairs(mdp: FlakyTramMDP) -> list[tuple[int, str]]:
    """Every (state, action) with the action valid in the state."""
    return [(s, a) for s in mdp.states() if not mdp.is_end(s) for a in mdp.actions(s)]


def scripted_rollout(mdp: FlakyTramMDP, rng: random.Random, *, allow_repeats: bool) -> list[tuple]:
    """A rollout from the start to the end of `mdp`, with actions chosen at random and
    rewards drawn as small integers (the agent does not know the MDP's rewards, so any
    numbers make a fair script, and varied ones expose a missing discount).

    Each step is (state, action, reward, next_state, is_end). Without `allow_repeats`
    the tram never fails, so no (state, action) pair occurs twice: the result of an
    every-visit update then does not depend on the order a loop visits the steps.
    """
    steps, state = [], mdp.start_state()
    while not mdp.is_end(state):
        action = rng.choice(mdp.actions(state))
        if action == mdp.TRAM:
            next_state = state if allow_repeats and rng.random() < 0.3 else 2 * state
        else:
            next_state = state + 1
        reward = float(rng.randint(-5, 3))
        steps.append((state, action, reward, next_state, mdp.is_end(next_state)))
        state = next_state
    return steps


def describe_step(step: tuple) -> str:
    """A step as the feedback shows it."""
    state, action, reward, next_state, is_end = step
    end = "the end of the rollout" if is_end else "not the end"
    return f"(state {state}, action {action!r}, reward {reward:g}, next state {next_state}, {end})"


def describe_town(town) -> str:
    """A tram town as the feedback names it: by its fares (the agent is told nothing else)."""
    return f"the tram town where walking costs {town.walk_cost:g} and the tram {town.tram_cost:g}"


def late_mean_utility(simulation: Simulation) -> float:
    """The mean utility of the second half of a simulation's trials, where a learning
    agent is judged (the first half is its start)."""
    return statistics.fmean(simulation.utilities[len(simulation.utilities) // 2 :])


def simulate_remote_runs(runs: Sequence[RemoteRun]) -> list[Simulation]:
    """The Simulation of each of `runs` (their agents in one session), simulated here and
    stepped side by side, as `rlcourse.simulate` runs each alone (see side_by_side). An
    invalid action, or a rollout longer than its `max_steps`, fails the part with a message
    that names the run's agent (`what`) and its town."""
    try:
        return simulate_side_by_side(runs)
    except RunError as error:
        run = runs[error.index]
        raise Failed(f"{run.what} in {describe_town(run.town)}: {error}") from None
