"""The flaky tram MDP: its states, actions, successors, and the errors it raises."""

import math

import pytest

from rlcourse import MDP, FlakyTramMDP, Step


def test_states_start_and_end():
    """States are 1..n, every rollout starts at 1, only n ends it, and there is no discounting."""
    mdp = FlakyTramMDP(num_locs=6, failure_prob=0.1)
    assert mdp.states() == [1, 2, 3, 4, 5, 6]
    assert mdp.start_state() == 1
    assert [s for s in mdp.states() if mdp.is_end(s)] == [6]
    assert mdp.discount() == 1.0


def test_defaults_are_the_lecture_example():
    """FlakyTramMDP() is the lecture's tram: six locations, failure probability 0.1."""
    mdp = FlakyTramMDP()
    assert (mdp.num_locs, mdp.failure_prob) == (6, 0.1)


def test_tram_is_valid_only_where_it_stays_on_the_street():
    """walk is valid when s + 1 <= n, tram when 2s <= n, and the end state has no actions."""
    mdp = FlakyTramMDP(num_locs=6)
    assert {s: mdp.actions(s) for s in mdp.states()} == {
        1: ["walk", "tram"],
        2: ["walk", "tram"],
        3: ["walk", "tram"],
        4: ["walk"],
        5: ["walk"],
        6: [],
    }


def test_walk_successor():
    """Walking from s always lands in s + 1 with reward -1."""
    mdp = FlakyTramMDP(num_locs=6, failure_prob=0.1)
    assert mdp.successors(4, "walk") == [Step("walk", 1.0, -1.0, 5)]


def test_tram_successors():
    """The tram from s reaches 2s with probability 1 - p and stays at s with probability p; both cost 2."""
    mdp = FlakyTramMDP(num_locs=6, failure_prob=0.1)
    steps = mdp.successors(3, "tram")
    assert {step.state: step.prob for step in steps} == pytest.approx({6: 0.9, 3: 0.1})
    assert all(step.action == "tram" and step.reward == -2.0 for step in steps)


def test_reliable_tram_has_one_successor():
    """With failure_prob = 0 the tram is deterministic: one successor, probability 1."""
    mdp = FlakyTramMDP(num_locs=6, failure_prob=0.0)
    assert mdp.successors(2, "tram") == [Step("tram", 1.0, -2.0, 4)]


@pytest.mark.parametrize("failure_prob", [0.0, 0.1, 0.5, 1.0])
def test_successor_probabilities_sum_to_one(failure_prob):
    """For every state and valid action the successor probabilities are non-negative and sum to 1."""
    mdp = FlakyTramMDP(num_locs=10, failure_prob=failure_prob)
    for state in mdp.states():
        for action in mdp.actions(state):
            probs = [step.prob for step in mdp.successors(state, action)]
            assert all(p >= 0 for p in probs)
            assert math.isclose(sum(probs), 1.0)


@pytest.mark.parametrize(
    "state, action, valid",
    [
        (4, "tram", ["walk"]),  # 2 * 4 > 6: the tram would leave the street
        (6, "walk", []),  # the end state: nothing may be done there
        (1, "fly", ["walk", "tram"]),  # not an action of the tram at all
    ],
)
def test_invalid_action_names_state_and_valid_actions(state, action, valid):
    """Asking for the successors of an invalid action raises a ValueError naming the state and the valid actions."""
    mdp = FlakyTramMDP(num_locs=6)
    with pytest.raises(ValueError) as error:
        mdp.successors(state, action)
    message = str(error.value)
    assert repr(action) in message
    assert f"state {state}" in message
    assert repr(valid) in message


@pytest.mark.parametrize("state", [0, 7, -1, "1"])
def test_unknown_state_is_refused(state):
    """actions() of something that is not a location 1..n raises a ValueError that names it."""
    mdp = FlakyTramMDP(num_locs=6)
    with pytest.raises(ValueError, match="is not a state") as error:
        mdp.actions(state)
    assert repr(state) in str(error.value)


@pytest.mark.parametrize("num_locs", [1, 0, -3])
def test_too_few_locations_are_refused(num_locs):
    """num_locs < 2 leaves no room for both a start and an end; the message shows the bad value."""
    with pytest.raises(ValueError, match="at least 2") as error:
        FlakyTramMDP(num_locs=num_locs)
    assert f"got {num_locs!r}" in str(error.value)


@pytest.mark.parametrize("num_locs", [6.0, 6.5, "6", True, None])
def test_non_integer_num_locs_is_refused(num_locs):
    """A num_locs that is not an int (a float, a string, a bool, None) is refused with a message showing it."""
    with pytest.raises(ValueError, match="integer") as error:
        FlakyTramMDP(num_locs=num_locs)
    assert f"got {num_locs!r}" in str(error.value)


@pytest.mark.parametrize("failure_prob", [-0.1, 1.5, float("nan"), "0.1"])
def test_failure_prob_outside_unit_interval_is_refused(failure_prob):
    """A failure probability that is not a number in [0, 1] is refused with a message showing it."""
    with pytest.raises(ValueError, match=r"\[0, 1\]") as error:
        FlakyTramMDP(num_locs=6, failure_prob=failure_prob)
    assert f"got {failure_prob!r}" in str(error.value)


@pytest.mark.parametrize("failure_prob", [0, 0.0, 1, 1.0])
def test_failure_prob_bounds_are_accepted(failure_prob):
    """The endpoints 0 and 1 are probabilities too, given as int or float; they are stored as floats."""
    mdp = FlakyTramMDP(num_locs=4, failure_prob=failure_prob)
    assert mdp.failure_prob == float(failure_prob)
    assert isinstance(mdp.failure_prob, float)


def test_repr_shows_the_parameters():
    """repr() shows both parameters, so error messages say which tram they are about."""
    assert repr(FlakyTramMDP(8, 0.25)) == "FlakyTramMDP(num_locs=8, failure_prob=0.25)"


def test_an_mdp_without_states_says_so():
    """An MDP that does not list its states raises NotImplementedError naming its class from states()."""

    class Corridor(MDP):
        """0 -> 1 by one step, without a states() method."""

        def start_state(self):
            return 0

        def is_end(self, state):
            return state == 1

        def actions(self, state):
            return [] if self.is_end(state) else ["go"]

        def successors(self, state, action):
            self.check_action(state, action)
            return [Step(action, 1.0, -1.0, state + 1)]

        def discount(self):
            return 1.0

    with pytest.raises(NotImplementedError, match="Corridor"):
        Corridor().states()


def test_numpy_integers_are_accepted_as_num_locs():
    """A location count that is a NumPy integer builds the same street as a plain int."""
    import numpy as np

    mdp = FlakyTramMDP(num_locs=np.int64(6))
    assert mdp.states() == [1, 2, 3, 4, 5, 6]
    assert type(mdp.num_locs) is int


@pytest.mark.parametrize("failure_prob", [True, False])
def test_a_boolean_failure_prob_is_refused(failure_prob):
    """True and False are not probabilities, even though Python treats them as 1 and 0."""
    with pytest.raises(ValueError, match="failure_prob"):
        FlakyTramMDP(failure_prob=failure_prob)


def test_other_fares_make_another_town_with_the_same_actions():
    """walk_cost and tram_cost set the rewards and nothing else: the states and actions are
    the lecture tram's, a dear tram makes walking everywhere optimal, and a fare that is
    not a finite number is refused with its name."""
    from rlcourse import value_iteration

    lecture, dear = FlakyTramMDP(num_locs=6), FlakyTramMDP(num_locs=6, walk_cost=1.0, tram_cost=5.0)
    assert [dear.actions(s) for s in dear.states()] == [lecture.actions(s) for s in lecture.states()]
    assert dear.successors(3, "tram") == [Step("tram", 0.9, -5.0, 6), Step("tram", 0.1, -5.0, 3)]
    assert dear.successors(3, "walk") == [Step("walk", 1.0, -1.0, 4)]
    assert value_iteration(lecture).policy[3] == "tram"
    assert set(value_iteration(dear).policy.values()) == {"walk"}
    assert repr(lecture) == "FlakyTramMDP(num_locs=6, failure_prob=0.1)"
    assert repr(dear) == "FlakyTramMDP(num_locs=6, failure_prob=0.1, walk_cost=1, tram_cost=5)"
    for bad in (float("nan"), True, "2"):
        with pytest.raises(ValueError, match="tram_cost must be a finite number"):
            FlakyTramMDP(tram_cost=bad)
