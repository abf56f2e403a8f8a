"""The RL setting: an agent that sees the world only through two calls.

The environment (see `simulate`) asks the agent `get_action(state)`, takes that
action in the MDP, and reports what happened with
`incorporate_feedback(state, action, reward, next_state, is_end)`. The agent never
sees the MDP itself; at most it is told which actions are valid in a state.
"""

from __future__ import annotations

import random
from abc import ABC, abstractmethod
from typing import Callable, Mapping

from .mdp import Action, State


class RLAlgorithm(ABC):
    """An agent: it chooses actions and learns from the feedback it gets."""

    @abstractmethod
    def get_action(self, state: State) -> Action:
        """The action to take in `state` (it may explore)."""

    @abstractmethod
    def incorporate_feedback(
        self, state: State, action: Action, reward: float, next_state: State, is_end: bool
    ) -> None:
        """Learn from one transition: in `state` the agent took `action`, received
        `reward` and landed in `next_state`; `is_end` says whether the rollout is over."""


class FixedPolicy(RLAlgorithm):
    """An agent that follows a fixed policy and learns nothing.

    `policy` is a function from state to action or a dict {state: action}.
    """

    def __init__(self, policy: Callable[[State], Action] | Mapping[State, Action]):
        self.policy = policy

    def get_action(self, state: State) -> Action:
        if isinstance(self.policy, Mapping):
            return self.policy[state]
        return self.policy(state)

    def incorporate_feedback(self, state, action, reward, next_state, is_end) -> None:
        pass


class RandomPolicy(RLAlgorithm):
    """An agent that picks uniformly among the valid actions and learns nothing.

    `actions(state)` lists the valid actions; `seed` fixes its choices.
    """

    def __init__(self, actions: Callable[[State], list[Action]], seed: int | None = None):
        self.actions = actions
        self.rng = random.Random(seed)

    def get_action(self, state: State) -> Action:
        return self.rng.choice(self.actions(state))

    def incorporate_feedback(self, state, action, reward, next_state, is_end) -> None:
        pass
