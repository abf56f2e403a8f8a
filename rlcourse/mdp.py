"""Markov decision processes: the environment an RL agent acts in.

An MDP is described by its start state, its end states, the actions valid in each
state, and for each (state, action) the list of possible successors, each a
`Step(action, prob, reward, state)`. The running example of the course is the
flaky tram.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from numbers import Integral, Real
from typing import Hashable, NamedTuple

State = Hashable
Action = Hashable


class Step(NamedTuple):
    """One possible outcome of taking `action`: with probability `prob` the agent
    receives `reward` and lands in `state`."""

    action: Action
    prob: float
    reward: float
    state: State


class MDP(ABC):
    """A Markov decision process.

    Subclasses define the five methods below. `states()` is only needed by the
    algorithms that sweep over every state (value iteration, policy evaluation).
    """

    @abstractmethod
    def start_state(self) -> State:
        """The state every rollout starts in."""

    @abstractmethod
    def is_end(self, state: State) -> bool:
        """Whether `state` ends the rollout (no action is taken there)."""

    @abstractmethod
    def actions(self, state: State) -> list[Action]:
        """The actions that are valid in `state` (empty in an end state)."""

    @abstractmethod
    def successors(self, state: State, action: Action) -> list[Step]:
        """The possible outcomes of taking `action` in `state`; probabilities sum to 1."""

    @abstractmethod
    def discount(self) -> float:
        """The discount gamma in [0, 1] applied to each later reward."""

    def states(self) -> list[State]:
        """Every state, for algorithms that sweep the whole state space."""
        raise NotImplementedError(f"{type(self).__name__} does not list its states")

    def check_action(self, state: State, action: Action) -> None:
        """Raise a ValueError that names the state and the valid actions if
        `action` may not be taken in `state`."""
        valid = self.actions(state)
        if action not in valid:
            raise ValueError(f"action {action!r} is not valid in state {state!r}; valid actions there: {valid!r}")


class FlakyTramMDP(MDP):
    """The flaky tram: get from location 1 to location `num_locs` as cheaply as possible.

    - `walk` goes from s to s + 1 and costs `walk_cost` (1 by default: reward -1);
      valid when s + 1 <= n.
    - `tram` goes from s to 2s with probability 1 - `failure_prob`, otherwise the
      tram fails and you stay at s; either way it costs `tram_cost` (2 by default:
      reward -2); valid when 2s <= n.

    States are the integers 1..n; the rollout starts at 1 and ends at n; discount 1.
    Other fares make another town with the same states and actions, where the best
    policy may differ: an agent can only tell the towns apart by the rewards it gets.
    """

    WALK = "walk"
    TRAM = "tram"

    def __init__(self, num_locs: int = 6, failure_prob: float = 0.1, walk_cost: float = 1.0, tram_cost: float = 2.0):
        if isinstance(num_locs, bool) or not isinstance(num_locs, Integral) or num_locs < 2:
            raise ValueError(
                f"num_locs must be an integer of at least 2 (a start and an end location), got {num_locs!r}"
            )
        if isinstance(failure_prob, bool) or not isinstance(failure_prob, Real) or not 0.0 <= failure_prob <= 1.0:
            raise ValueError(f"failure_prob must be a probability in [0, 1], got {failure_prob!r}")
        for name, cost in (("walk_cost", walk_cost), ("tram_cost", tram_cost)):
            if isinstance(cost, bool) or not isinstance(cost, Real) or not math.isfinite(cost):
                raise ValueError(f"{name} must be a finite number, got {cost!r}")
        self.num_locs = int(num_locs)
        self.failure_prob = float(failure_prob)
        self.walk_cost = float(walk_cost)
        self.tram_cost = float(tram_cost)

    def __repr__(self) -> str:
        fares = (
            ""
            if (self.walk_cost, self.tram_cost) == (1.0, 2.0)
            else (f", walk_cost={self.walk_cost:g}, tram_cost={self.tram_cost:g}")
        )
        return f"FlakyTramMDP(num_locs={self.num_locs}, failure_prob={self.failure_prob}{fares})"

    def start_state(self) -> int:
        return 1

    def is_end(self, state: int) -> bool:
        return state == self.num_locs

    def actions(self, state: int) -> list[str]:
        self._check_state(state)
        valid = []
        if state + 1 <= self.num_locs:
            valid.append(self.WALK)
        if 2 * state <= self.num_locs:
            valid.append(self.TRAM)
        return valid

    def successors(self, state: int, action: str) -> list[Step]:
        self.check_action(state, action)
        if action == self.WALK:
            return [Step(action, 1.0, -self.walk_cost, state + 1)]
        steps = [Step(action, 1.0 - self.failure_prob, -self.tram_cost, 2 * state)]
        if self.failure_prob > 0:
            steps.append(Step(action, self.failure_prob, -self.tram_cost, state))
        return steps

    def discount(self) -> float:
        return 1.0

    def states(self) -> list[int]:
        return list(range(1, self.num_locs + 1))

    def _check_state(self, state: int) -> None:
        if state not in range(1, self.num_locs + 1):
            raise ValueError(f"{state!r} is not a state of {self!r}; states are 1..{self.num_locs}")
