"""Policy evaluation and value iteration: what the agent could compute if it knew the MDP.

Both return a `Values`: the value of every state and the policy that is greedy
with respect to those values. They need `mdp.states()`, so they only work for
finite MDPs.

    V^pi(s) = sum_a pi(a | s) sum_{s'} T(s, a, s') [R(s, a, s') + gamma V^pi(s')]
    V*(s)   = max_a sum_{s'} T(s, a, s') [R(s, a, s') + gamma V*(s')]

A deterministic policy gives one action a state (pi(a | s) is 1 for it); a stochastic
one gives a probability to each valid action.
"""

from __future__ import annotations

from typing import Callable, Mapping, NamedTuple

import numpy as np

from .mdp import MDP, Action, State

Policy = Callable[[State], Action | Mapping[Action, float]]


class Values(NamedTuple):
    """`values[s]` is the value of state s (0 at an end state); `policy[s]` is the
    greedy action at every state that is not an end state."""

    values: dict[State, float]
    policy: dict[State, Action]


def q_value(mdp: MDP, values: Mapping[State, float], state: State, action: Action) -> float:
    """Q(s, a) = sum_{s'} T(s, a, s') [R(s, a, s') + gamma V(s')]: take `action`, then
    collect what `values` promises from wherever you land."""
    gamma = mdp.discount()
    return sum(step.prob * (step.reward + gamma * values[step.state]) for step in mdp.successors(state, action))


def greedy_policy(mdp: MDP, values: Mapping[State, float]) -> dict[State, Action]:
    """The action with the highest Q in every non-end state; ties go to the action
    listed first by `mdp.actions`."""
    policy = {}
    for state in mdp.states():
        if mdp.is_end(state):
            continue
        actions = mdp.actions(state)
        qs = [q_value(mdp, values, state, action) for action in actions]
        best = max(qs)
        # A tolerance, so that rounding in the last digit does not decide a tie.
        policy[state] = next(a for a, q in zip(actions, qs) if q >= best - 1e-12)
    return policy


def value_iteration(mdp: MDP, tolerance: float = 1e-12, max_iterations: int = 100_000) -> Values:
    """Compute V* by repeating the Bellman optimality update until no value moves
    by more than `tolerance`; return V* and the optimal policy pi*.

    Raises RuntimeError if the values have not settled after `max_iterations` sweeps
    (for example an MDP with discount 1 in which some state never reaches an end).
    """
    if max_iterations < 1:
        raise ValueError(f"max_iterations must be at least 1, got {max_iterations}")
    states = mdp.states()
    values = {state: 0.0 for state in states}
    for _ in range(max_iterations):
        new_values = {
            state: 0.0
            if mdp.is_end(state)
            else max(q_value(mdp, values, state, action) for action in mdp.actions(state))
            for state in states
        }
        change = max(abs(new_values[s] - values[s]) for s in states)
        values = new_values
        if change <= tolerance:
            return Values(values, greedy_policy(mdp, values))
    raise RuntimeError(
        f"value iteration did not converge within {max_iterations} sweeps (last change {change:.3g}); "
        "is there a state from which no end state can be reached while the discount is 1?"
    )


def policy_evaluation(mdp: MDP, pi: Policy | Mapping[State, Action]) -> Values:
    """Compute V^pi exactly by solving the linear system (I - gamma P_pi) V = R_pi;
    return V^pi and the policy that is greedy with respect to it (one step of
    policy improvement).

    `pi` is a function from state to action or a dict {state: action}; for a
    stochastic policy, a function from state to a dict {action: probability} over
    valid actions (probabilities that are not negative and sum to 1). Raises
    ValueError if pi picks an action that is not valid, gives probabilities that are
    not a distribution, or if under pi some state never reaches an end state (the
    expected utility is then not finite).
    """
    if isinstance(pi, Mapping):
        missing = [s for s in mdp.states() if not mdp.is_end(s) and s not in pi]
        if missing:
            raise ValueError(f"the policy gives no action for the states {missing}")
        choose = pi.__getitem__
    else:
        choose = pi
    states = mdp.states()
    index = {state: i for i, state in enumerate(states)}
    gamma = mdp.discount()
    transition = np.zeros((len(states), len(states)))
    expected_reward = np.zeros(len(states))
    for state in states:
        if mdp.is_end(state):
            continue
        for action, weight in _distribution(choose(state), state).items():
            for step in mdp.successors(state, action):
                transition[index[state], index[step.state]] += weight * step.prob
                expected_reward[index[state]] += weight * step.prob * step.reward
    system = np.eye(len(states)) - gamma * transition
    if np.linalg.matrix_rank(system) < len(states):
        raise ValueError("under this policy some state never reaches an end state, so its value is not finite")
    solution = np.linalg.solve(system, expected_reward)
    values = {state: float(solution[index[state]]) for state in states}
    return Values(values, greedy_policy(mdp, values))


def _distribution(choice, state: State) -> Mapping[Action, float]:
    """pi(. | state) as {action: probability}: a single action has probability 1."""
    if not isinstance(choice, Mapping):
        return {choice: 1.0}
    if any(not isinstance(p, (int, float)) or p < 0 for p in choice.values()) or abs(sum(choice.values()) - 1) > 1e-9:
        raise ValueError(f"the policy's probabilities at state {state!r} are not a distribution: {dict(choice)!r}")
    return choice
