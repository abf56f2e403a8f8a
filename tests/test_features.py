"""Indicator features: one_hot, phi(s) and phi(s, a) as torch vectors."""

import subprocess
import sys

import pytest
import torch

from rlcourse import FlakyTramMDP, one_hot, state_action_indicator, state_indicator

TRAM = FlakyTramMDP(6, 0.1)
ACTIONS = ["walk", "tram"]


def test_one_hot():
    """one_hot(2, 5) is the float32 vector (0, 0, 1, 0, 0)."""
    vector = one_hot(2, 5)
    assert vector.shape == (5,)
    assert vector.dtype == torch.float32
    assert vector.tolist() == [0.0, 0.0, 1.0, 0.0, 0.0]


@pytest.mark.parametrize("index", [-1, 5, 17])
def test_one_hot_index_out_of_range(index):
    """An index outside 0..size-1 raises an IndexError naming the index and the size (no wrap-around for -1)."""
    with pytest.raises(IndexError, match=f"index {index} is outside a one-hot vector of size 5"):
        one_hot(index, 5)


def test_one_hot_vectors_are_independent():
    """Each call returns a fresh tensor: changing one does not change the next."""
    first = one_hot(0, 3)
    first[1] = 7.0
    assert one_hot(0, 3).tolist() == [1.0, 0.0, 0.0]


def test_state_indicator():
    """phi(s) over the tram's states 1..6 has its 1 at position s - 1."""
    for s in TRAM.states():
        phi = state_indicator(s, TRAM.states())
        assert phi.shape == (6,)
        assert phi.dtype == torch.float32
        assert phi.sum() == 1.0
        assert phi[s - 1] == 1.0


def test_state_action_indicator_positions():
    """phi(s, a) over states 1..6 and actions ["walk", "tram"] has its 1 at (s - 1) * 2 + index(a)."""
    for s in TRAM.states():
        for a in ACTIONS:
            phi = state_action_indicator(s, a, TRAM.states(), ACTIONS)
            assert phi.shape == (12,)
            assert phi.dtype == torch.float32
            assert phi.nonzero().flatten().tolist() == [(s - 1) * 2 + ACTIONS.index(a)]


def test_state_action_indicator_gives_every_pair_its_own_feature():
    """The 12 (state, action) pairs of the tram map onto the 12 positions one to one, so a linear model over
    phi(s, a) can hold one number per table entry."""
    stacked = torch.stack(
        [state_action_indicator(s, a, TRAM.states(), ACTIONS) for s in TRAM.states() for a in ACTIONS]
    )
    assert torch.equal(stacked, torch.eye(12))


def test_state_action_indicator_examples():
    """Two worked examples: (1, walk) is position 0, (3, tram) is position 2 * 2 + 1 = 5."""
    assert state_action_indicator(1, "walk", TRAM.states(), ACTIONS).argmax() == 0
    assert state_action_indicator(3, "tram", TRAM.states(), ACTIONS).argmax() == 5


def test_features_accept_any_sequence():
    """States and actions may be given as tuples or ranges, not only lists."""
    assert state_indicator(3, range(1, 7)).argmax() == 2
    assert state_action_indicator(2, "tram", range(1, 7), ("walk", "tram")).argmax() == 3


@pytest.mark.parametrize("state", [0, 7, "1"])
def test_unknown_state(state):
    """A state that is not in the list raises a ValueError that names it and lists the known states."""
    with pytest.raises(ValueError) as error:
        state_indicator(state, TRAM.states())
    assert str(error.value) == f"state {state!r} is not one of [1, 2, 3, 4, 5, 6]"
    with pytest.raises(ValueError, match=f"state {state!r} is not one of"):
        state_action_indicator(state, "walk", TRAM.states(), ACTIONS)


def test_unknown_action():
    """An action that is not in the list raises a ValueError that names it and lists the known actions."""
    with pytest.raises(ValueError) as error:
        state_action_indicator(1, "fly", TRAM.states(), ACTIONS)
    assert str(error.value) == "action 'fly' is not one of ['walk', 'tram']"


def test_torch_is_imported_only_when_a_feature_is_asked_for():
    """`import rlcourse` leaves torch alone (tabular code never waits for its import);
    asking for a feature function imports it, and an unknown name is still an error."""
    script = (
        "import sys, rlcourse\n"
        "assert 'torch' not in sys.modules, 'import rlcourse imported torch'\n"
        "from rlcourse import state_indicator\n"
        "assert 'torch' in sys.modules and state_indicator(2, [1, 2]).tolist() == [0.0, 1.0]\n"
        "try:\n"
        "    rlcourse.no_such_name\n"
        "except AttributeError as error:\n"
        "    print(error)\n"
    )
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "has no attribute 'no_such_name'" in done.stdout
