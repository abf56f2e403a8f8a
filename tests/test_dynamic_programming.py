"""Value iteration and policy evaluation: the exact answers the learning agents are measured against."""

from fractions import Fraction

import pytest

from rlcourse import MDP, FlakyTramMDP, Step, policy_evaluation, q_value, value_iteration

#: V* of the lecture's tram (n = 6, p = 0.1), worked out by hand:
#: V*(3) = -2 + 0.1 V*(3) gives -20/9, and walking back from there adds -1 per location.
LECTURE_V_STAR = {1: Fraction(-38, 9), 2: Fraction(-29, 9), 3: Fraction(-20, 9), 4: -2, 5: -1, 6: 0}
LECTURE_PI_STAR = {1: "walk", 2: "walk", 3: "tram", 4: "walk", 5: "walk"}


def walk_only(state):
    """The policy that never takes the tram."""
    return "walk"


class Trap(MDP):
    """One state that loops onto itself with reward -1 forever: with discount 1 no value is finite."""

    def start_state(self):
        return "here"

    def is_end(self, state):
        return False

    def actions(self, state):
        return ["wait"]

    def successors(self, state, action):
        self.check_action(state, action)
        return [Step(action, 1.0, -1.0, "here")]

    def discount(self):
        return 1.0

    def states(self):
        return ["here"]


def test_value_iteration_on_the_lecture_tram():
    """For n = 6, p = 0.1, V* is (-38/9, -29/9, -20/9, -2, -1, 0) within 1e-9."""
    result = value_iteration(FlakyTramMDP(6, 0.1))
    assert set(result.values) == set(LECTURE_V_STAR)
    for state, expected in LECTURE_V_STAR.items():
        assert result.values[state] == pytest.approx(float(expected), abs=1e-9), f"V*({state})"


def test_optimal_policy_on_the_lecture_tram():
    """For n = 6, p = 0.1 the optimal policy walks everywhere except at 3, where it takes the tram to 6."""
    assert value_iteration(FlakyTramMDP(6, 0.1)).policy == LECTURE_PI_STAR


def test_value_iteration_on_a_flakier_longer_tram():
    """For n = 10, p = 0.4, V*(1) = -22/3 and the tram is worth taking only at 5 (straight to the end)."""
    result = value_iteration(FlakyTramMDP(10, 0.4))
    assert result.values[1] == pytest.approx(-22 / 3, abs=1e-6)
    assert [s for s, a in result.policy.items() if a == "tram"] == [5]
    assert set(result.policy) == set(range(1, 10)), "a policy for every state but the end"


def test_reliable_tram_values():
    """With a tram that never fails (n = 8, p = 0) V* is the cost of the cheapest path: walking 1 -> 2 (1) and
    taking the tram 2 -> 4 -> 8 (2 + 2) costs 5, less than the tram all the way (6) or walking (7)."""
    result = value_iteration(FlakyTramMDP(8, 0.0))
    assert result.values[1] == pytest.approx(-5.0, abs=1e-12)
    assert result.values[4] == pytest.approx(-2.0, abs=1e-12)
    assert (result.policy[1], result.policy[4]) == ("walk", "tram")


def test_ties_go_to_the_first_listed_action():
    """At 2 on the reliable tram (n = 8, p = 0), walking (-1 + V(3) = -4) and the tram (-2 + V(4) = -4) tie;
    the greedy policy then picks the action listed first by mdp.actions, walk."""
    mdp = FlakyTramMDP(8, 0.0)
    result = value_iteration(mdp)
    assert q_value(mdp, result.values, 2, "walk") == pytest.approx(q_value(mdp, result.values, 2, "tram"))
    assert mdp.actions(2)[0] == "walk"
    assert result.policy[2] == "walk"


@pytest.mark.parametrize("num_locs, failure_prob", [(6, 0.1), (10, 0.4), (13, 0.0), (20, 0.7)])
def test_values_satisfy_the_bellman_optimality_equation(num_locs, failure_prob):
    """V*(s) = max_a Q*(s, a) at every non-end state, and the policy picks an action that attains the max."""
    mdp = FlakyTramMDP(num_locs, failure_prob)
    result = value_iteration(mdp)
    for state in mdp.states():
        if mdp.is_end(state):
            assert result.values[state] == 0.0
            continue
        qs = {a: q_value(mdp, result.values, state, a) for a in mdp.actions(state)}
        assert result.values[state] == pytest.approx(max(qs.values()), abs=1e-9)
        assert qs[result.policy[state]] == pytest.approx(max(qs.values()), abs=1e-9)


@pytest.mark.parametrize("num_locs, failure_prob", [(6, 0.1), (10, 0.4), (20, 0.7)])
def test_evaluating_the_optimal_policy_gives_v_star(num_locs, failure_prob):
    """Policy evaluation of pi* (solving a linear system) agrees with value iteration (iterating to a fixed point)."""
    mdp = FlakyTramMDP(num_locs, failure_prob)
    optimal = value_iteration(mdp)
    evaluated = policy_evaluation(mdp, optimal.policy)
    for state in mdp.states():
        assert evaluated.values[state] == pytest.approx(optimal.values[state], abs=1e-9)


@pytest.mark.parametrize("policy", [walk_only, {s: "walk" for s in range(1, 6)}], ids=["function", "dict"])
def test_walk_only_policy(policy):
    """Walking from 1 to 6 costs 5: V(s) = -(6 - s), whether the policy is a function or a dict."""
    result = policy_evaluation(FlakyTramMDP(6, 0.1), policy)
    assert result.values[1] == pytest.approx(-5.0, abs=1e-12)
    assert result.values == pytest.approx({s: -(6.0 - s) for s in range(1, 7)}, abs=1e-12)


def test_one_step_of_policy_improvement():
    """The policy greedy with respect to V^walk already is pi*: the tram at 3 beats walking (-2.3 > -3),
    while at 1 and 2 it does not."""
    result = policy_evaluation(FlakyTramMDP(6, 0.1), walk_only)
    assert result.policy == LECTURE_PI_STAR


def test_policy_evaluation_of_a_stochastic_tram_policy():
    """Always taking the tram where it runs: V(3) = -2 + 0.1 V(3), so V(3) = -20/9; V(1) solves
    V(1) = -2 + 0.9 V(2) + 0.1 V(1) with V(2) = -2 + 0.9 V(4) + 0.1 V(2)."""
    mdp = FlakyTramMDP(6, 0.1)
    result = policy_evaluation(mdp, lambda s: "tram" if "tram" in mdp.actions(s) else "walk")
    v4 = -2.0
    v2 = (-2 + 0.9 * v4) / 0.9
    v1 = (-2 + 0.9 * v2) / 0.9
    assert result.values[3] == pytest.approx(-20 / 9, abs=1e-12)
    assert result.values[2] == pytest.approx(v2, abs=1e-12)
    assert result.values[1] == pytest.approx(v1, abs=1e-12)


def test_improper_policy_is_refused():
    """A tram that always fails (p = 1) taken at 1 forever never reaches the end: policy evaluation refuses it."""
    mdp = FlakyTramMDP(6, failure_prob=1.0)
    always_tram_at_1 = {1: "tram", 2: "walk", 3: "walk", 4: "walk", 5: "walk"}
    with pytest.raises(ValueError, match="never reaches an end state"):
        policy_evaluation(mdp, always_tram_at_1)


def test_value_iteration_avoids_the_broken_tram():
    """With p = 1 value iteration still converges: the optimal policy never boards the broken tram."""
    result = value_iteration(FlakyTramMDP(6, failure_prob=1.0))
    assert set(result.policy.values()) == {"walk"}
    assert result.values[1] == pytest.approx(-5.0, abs=1e-9)


def test_policy_with_an_invalid_action_is_refused():
    """A policy that takes the tram at 4 (where 2 * 4 > 6) is refused with the state and the valid actions named."""
    policy = {1: "walk", 2: "walk", 3: "walk", 4: "tram", 5: "walk"}
    with pytest.raises(ValueError, match=r"'tram' is not valid in state 4.*\['walk'\]"):
        policy_evaluation(FlakyTramMDP(6, 0.1), policy)


def test_value_iteration_reports_divergence():
    """With discount 1 and a state that never ends, the values never settle: value iteration says so
    instead of looping."""
    with pytest.raises(RuntimeError, match="did not converge within 50 sweeps"):
        value_iteration(Trap(), max_iterations=50)


def test_discount_is_applied(chain):
    """With discount 0.5 and rewards 1, 2, 4 the value of the start is 1 + 0.5 * 2 + 0.25 * 4 = 3."""
    by_evaluation = policy_evaluation(chain, lambda s: "go")
    by_iteration = value_iteration(chain)
    expected = {0: 3.0, 1: 4.0, 2: 4.0, 3: 0.0}  # e.g. V(1) = 2 + 0.5 * 4
    assert by_evaluation.values == pytest.approx(expected, abs=1e-12)
    assert by_iteration.values == pytest.approx(expected, abs=1e-12)


def test_q_value():
    """Q(s, a) is the expected reward plus the value of where you land: Q(2, tram) under V = 0 is -2."""
    mdp = FlakyTramMDP(6, 0.1)
    zero = {s: 0.0 for s in mdp.states()}
    assert q_value(mdp, zero, 2, "tram") == pytest.approx(-2.0)
    values = {s: -(6.0 - s) for s in mdp.states()}  # V^walk
    assert q_value(mdp, values, 3, "tram") == pytest.approx(0.9 * (-2 + 0) + 0.1 * (-2 - 3))


def test_value_iteration_refuses_zero_iterations():
    """Asking for no sweeps at all is a mistake that gets a clear message."""
    with pytest.raises(ValueError, match="max_iterations"):
        value_iteration(FlakyTramMDP(), max_iterations=0)


def test_a_dict_policy_must_cover_every_state():
    """A dict policy that forgets a non-end state is refused, naming the state."""
    with pytest.raises(ValueError, match=r"\[5\]"):
        policy_evaluation(FlakyTramMDP(), {1: "walk", 2: "walk", 3: "tram", 4: "walk"})
