"""Indicator (one-hot) features, the bridge from tables to function approximation.

With one feature per state, or per (state, action) pair, a linear model can store
exactly one number per table entry, so it reproduces the tabular algorithms; richer
features let it generalise between states.
"""

from __future__ import annotations

from typing import Sequence

import torch

from .mdp import Action, State


def one_hot(index: int, size: int) -> torch.Tensor:
    """A float32 vector of shape (size,) that is 1 at `index` and 0 elsewhere."""
    if not 0 <= index < size:
        raise IndexError(f"index {index} is outside a one-hot vector of size {size}")
    vector = torch.zeros(size)
    vector[index] = 1.0
    return vector


def state_indicator(state: State, states: Sequence[State]) -> torch.Tensor:
    """phi(s): shape (len(states),), a 1 in the position of `state` in `states`."""
    return one_hot(_position(state, states, "state"), len(states))


def state_action_indicator(
    state: State, action: Action, states: Sequence[State], actions: Sequence[Action]
) -> torch.Tensor:
    """phi(s, a): shape (len(states) * len(actions),), a 1 at position
    index(s) * len(actions) + index(a), so the pairs are ordered
    (s1, a1), (s1, a2), ..., (s2, a1), ..."""
    position = _position(state, states, "state") * len(actions) + _position(action, actions, "action")
    return one_hot(position, len(states) * len(actions))


def _position(item, items: Sequence, kind: str) -> int:
    try:
        return list(items).index(item)
    except ValueError:
        raise ValueError(f"{kind} {item!r} is not one of {list(items)!r}") from None
