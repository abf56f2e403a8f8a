"""simulate: the loop that runs an agent in an MDP and adds up what it earns."""

import math
import random
import statistics

import pytest

from rlcourse import FixedPolicy, FlakyTramMDP, RandomPolicy, RLAlgorithm, Step, simulate, value_iteration
from rlcourse.simulate import sample_successor

LECTURE_PI_STAR = {1: "walk", 2: "walk", 3: "tram", 4: "walk", 5: "walk"}


class Recorder(RLAlgorithm):
    """Follows a policy and remembers every call to incorporate_feedback."""

    def __init__(self, policy):
        self.policy = policy
        self.feedback = []

    def get_action(self, state):
        return self.policy[state]

    def incorporate_feedback(self, state, action, reward, next_state, is_end):
        self.feedback.append((state, action, reward, next_state, is_end))


class AlwaysTram(RLAlgorithm):
    """Asks for the tram everywhere, also where it does not run."""

    def get_action(self, state):
        return "tram"

    def incorporate_feedback(self, state, action, reward, next_state, is_end):
        pass


def test_optimal_policy_earns_v_star_on_average():
    """Over 20,000 trials the mean utility of pi* is within 4 standard errors of V*(1) = -38/9.

    The standard error is the sample standard deviation of the utilities over sqrt(20,000).
    """
    mdp = FlakyTramMDP(6, 0.1)
    v_star = value_iteration(mdp).values[mdp.start_state()]
    result = simulate(mdp, FixedPolicy(LECTURE_PI_STAR), num_trials=20_000, seed=0)
    assert len(result.utilities) == 20_000
    assert result.mean_utility == pytest.approx(statistics.fmean(result.utilities))
    standard_error = statistics.stdev(result.utilities) / math.sqrt(len(result.utilities))
    assert standard_error > 0, "the tram fails sometimes, so the utilities must vary"
    assert abs(result.mean_utility - v_star) < 4 * standard_error


def test_tram_fails_with_its_failure_probability():
    """In the traces of pi*, the share of tram rides that leave you where you were is 0.1 within 4 standard errors."""
    mdp = FlakyTramMDP(6, 0.1)
    result = simulate(mdp, FixedPolicy(LECTURE_PI_STAR), num_trials=5_000, seed=1, trace=True)
    rides = [t for trace in result.traces for t in trace if t.action == "tram"]
    failures = sum(t.next_state == t.state for t in rides)
    share, standard_error = failures / len(rides), math.sqrt(0.1 * 0.9 / len(rides))
    assert abs(share - 0.1) < 4 * standard_error


def test_same_seed_same_utilities():
    """Two runs with the same seed see the same tram failures, so they return the same utilities."""
    mdp = FlakyTramMDP(6, 0.5)
    first = simulate(mdp, FixedPolicy(LECTURE_PI_STAR), num_trials=200, seed=42)
    second = simulate(mdp, FixedPolicy(LECTURE_PI_STAR), num_trials=200, seed=42)
    assert first.utilities == second.utilities


def test_different_seeds_different_utilities():
    """Runs with different seeds see different tram failures (with p = 0.5 over 200 trials)."""
    mdp = FlakyTramMDP(6, 0.5)
    first = simulate(mdp, FixedPolicy(LECTURE_PI_STAR), num_trials=200, seed=1)
    second = simulate(mdp, FixedPolicy(LECTURE_PI_STAR), num_trials=200, seed=2)
    assert first.utilities != second.utilities


def test_agents_built_alike_behave_alike():
    """Two RandomPolicy agents with the same seed, in environments with the same seed, earn the same utilities;
    another agent seed changes them."""
    mdp = FlakyTramMDP(10, 0.3)

    def run(agent_seed):
        return simulate(mdp, RandomPolicy(mdp.actions, seed=agent_seed), num_trials=100, seed=7).utilities

    assert run(3) == run(3)
    assert run(3) != run(4)


def test_trace_is_consistent_with_the_utilities():
    """With trace=True each trial's transitions run from the start to the end state, chain up, use valid actions
    with the tram's rewards, flag is_end only on the last step, and add up to the trial's utility."""
    mdp = FlakyTramMDP(6, 0.3)
    result = simulate(mdp, RandomPolicy(mdp.actions, seed=0), num_trials=50, seed=0, trace=True)
    assert len(result.traces) == len(result.utilities) == 50
    for trace, utility in zip(result.traces, result.utilities):
        assert trace[0].state == mdp.start_state()
        assert trace[-1].next_state == 6 and trace[-1].is_end
        assert not any(t.is_end for t in trace[:-1])
        for before, after in zip(trace, trace[1:]):
            assert before.next_state == after.state
        for t in trace:
            assert t.action in mdp.actions(t.state)
            assert t.reward == {"walk": -1.0, "tram": -2.0}[t.action]
            assert t.next_state in {s.state for s in mdp.successors(t.state, t.action)}
        assert utility == pytest.approx(sum(t.reward for t in trace))


def test_no_trace_by_default():
    """Without trace=True no transitions are kept."""
    assert simulate(FlakyTramMDP(), FixedPolicy(LECTURE_PI_STAR), num_trials=3, seed=0).traces is None


def test_agent_is_told_what_the_trace_records():
    """incorporate_feedback receives exactly the transitions of the trace, in order."""
    mdp = FlakyTramMDP(6, 0.5)
    agent = Recorder(LECTURE_PI_STAR)
    result = simulate(mdp, agent, num_trials=20, seed=3, trace=True)
    assert agent.feedback == [tuple(t) for trace in result.traces for t in trace]


def test_discount_is_applied(chain):
    """With discount 0.5 and rewards 1, 2, 4 each trial's utility is 1 + 0.5 * 2 + 0.25 * 4 = 3, not 7."""
    result = simulate(chain, FixedPolicy(lambda s: "go"), num_trials=4, seed=0, trace=True)
    assert [t.reward for t in result.traces[0]] == [1.0, 2.0, 4.0]
    assert result.utilities == [3.0] * 4
    assert result.mean_utility == 3.0


@pytest.mark.parametrize("num_trials", [0, -1, 2.5, "10", True])
def test_num_trials_must_be_positive(num_trials):
    """num_trials < 1 or not an integer is refused with a message that shows it."""
    with pytest.raises(ValueError, match="num_trials must be a positive integer") as error:
        simulate(FlakyTramMDP(), FixedPolicy(LECTURE_PI_STAR), num_trials=num_trials)
    assert repr(num_trials) in str(error.value)


@pytest.mark.parametrize("max_steps", [0, -5])
def test_max_steps_must_be_positive(max_steps):
    """max_steps < 1 is refused with a message that shows it."""
    with pytest.raises(ValueError, match="max_steps must be a positive integer") as error:
        simulate(FlakyTramMDP(), FixedPolicy(LECTURE_PI_STAR), num_trials=1, max_steps=max_steps)
    assert repr(max_steps) in str(error.value)


def test_invalid_action_from_the_agent_is_refused():
    """An agent that asks for the tram at 4 (where 2 * 4 > 6) gets a ValueError naming the state and
    the valid actions."""
    mdp = FlakyTramMDP(6, failure_prob=0.0)  # the tram always works: 1 -> 2 -> 4, then the bad request
    with pytest.raises(ValueError) as error:
        simulate(mdp, AlwaysTram(), num_trials=1, seed=0)
    message = str(error.value)
    assert "'tram' is not valid in state 4" in message
    assert "['walk']" in message


def test_agent_is_not_told_about_an_invalid_action():
    """The invalid action is refused before anything is reported back: the agent only hears about valid steps."""
    agent = Recorder({1: "walk", 2: "walk", 3: "walk", 4: "tram"})
    with pytest.raises(ValueError):
        simulate(FlakyTramMDP(6, 0.1), agent, num_trials=1, seed=0)
    assert [f[:2] for f in agent.feedback] == [(1, "walk"), (2, "walk"), (3, "walk")]


def broken_tram_at_one():
    """A tram that always fails, and an agent that keeps taking it from 1: the rollout never ends."""
    return FlakyTramMDP(6, failure_prob=1.0), FixedPolicy({1: "tram"})


def test_endless_rollout_raises_and_says_how_to_fix_it():
    """A rollout still going after max_steps raises a RuntimeError that names max_steps and the two remedies."""
    mdp, agent = broken_tram_at_one()
    with pytest.raises(RuntimeError) as error:
        simulate(mdp, agent, num_trials=3, seed=0, max_steps=50)
    message = str(error.value)
    assert "max_steps=50" in message
    assert "raise max_steps" in message
    assert "truncate=True" in message


def test_truncate_cuts_off_endless_rollouts_with_a_warning():
    """With truncate=True an endless rollout stops at max_steps with the utility earned so far (50 failed rides,
    -2 each), is flagged in `truncated`, and a warning says how many were cut off."""
    mdp, agent = broken_tram_at_one()
    with pytest.warns(UserWarning, match="3 of 3 rollouts were cut off at max_steps=50"):
        result = simulate(mdp, agent, num_trials=3, seed=0, max_steps=50, truncate=True, trace=True)
    assert result.truncated == [True, True, True]
    assert result.utilities == [-100.0] * 3
    assert [len(trace) for trace in result.traces] == [50] * 3
    assert not result.traces[0][-1].is_end


def test_rollout_ending_on_the_last_allowed_step_is_not_truncated():
    """A rollout that reaches the end in exactly max_steps steps is complete: no error, no flag."""
    walk = FixedPolicy(lambda s: "walk")
    result = simulate(FlakyTramMDP(6, 0.1), walk, num_trials=2, seed=0, max_steps=5)
    assert result.utilities == [-5.0, -5.0]
    assert result.truncated == [False, False]


def test_only_cut_off_trials_are_flagged(recwarn):
    """When some trials end in time and others do not, `truncated` flags exactly the ones that did not."""
    mdp = FlakyTramMDP(6, failure_prob=0.5)
    tram_first = FixedPolicy({1: "tram", 2: "walk", 3: "walk", 4: "walk", 5: "walk"})
    result = simulate(mdp, tram_first, num_trials=200, seed=0, max_steps=6, trace=True, truncate=True)
    # Tram (1 -> 2) then four walks takes 5 steps; every failed ride costs one more step.
    for trace, cut_off in zip(result.traces, result.truncated):
        failed_rides = sum(t.action == "tram" and t.next_state == 1 for t in trace)
        assert cut_off == (failed_rides >= 2)
    assert 0 < sum(result.truncated) < 200
    assert len(recwarn) == 1 and f"{sum(result.truncated)} of 200" in str(recwarn[0].message)


def test_no_warning_when_nothing_is_cut_off(recwarn):
    """truncate=True on rollouts that all end issues no warning."""
    result = simulate(FlakyTramMDP(), FixedPolicy(LECTURE_PI_STAR), num_trials=50, seed=0, truncate=True)
    assert not any(result.truncated)
    assert len(recwarn) == 0


def test_progress_bar(capsys):
    """progress=True shows a tqdm bar (on stderr) with the running mean, and returns the same result as without."""
    mdp = FlakyTramMDP(6, 0.1)
    with_bar = simulate(mdp, FixedPolicy(LECTURE_PI_STAR), num_trials=100, seed=5, progress=True)
    bar = capsys.readouterr().err
    without = simulate(mdp, FixedPolicy(LECTURE_PI_STAR), num_trials=100, seed=5)
    assert with_bar == without
    assert "simulate" in bar and "100/100" in bar and "mean_utility" in bar
    assert capsys.readouterr().err == "", "no bar unless asked for"


def test_sample_successor_follows_the_probabilities():
    """sample_successor draws each step with its probability (here 0.25 / 0.75, within 4 standard errors)."""
    steps = [Step("go", 0.25, 0.0, "left"), Step("go", 0.75, 0.0, "right")]
    rng = random.Random(0)
    draws = 20_000
    left = sum(sample_successor(steps, rng).state == "left" for _ in range(draws))
    assert abs(left / draws - 0.25) < 4 * math.sqrt(0.25 * 0.75 / draws)


def test_sample_successor_never_draws_an_impossible_step():
    """A step with probability 0 (the tram of a p = 1 MDP reaching 2s) is never drawn."""
    steps = FlakyTramMDP(6, failure_prob=1.0).successors(1, "tram")
    rng = random.Random(0)
    assert {sample_successor(steps, rng).state for _ in range(1_000)} == {1}


def test_the_environment_does_not_share_the_stream_of_an_agent_seeded_alike(monkeypatch):
    """simulate(seed=7) draws transitions from a stream of its own: not the numbers that
    random.Random(7), the generator of an agent built with seed 7, would give (which
    would tie the agent's choices to the tram's failures)."""
    import importlib

    simulate_module = importlib.import_module("rlcourse.simulate")  # the module, not the function of that name

    states = []
    original = simulate_module.sample_successor

    def spy(steps, rng):
        states.append(rng.getstate())
        return original(steps, rng)

    monkeypatch.setattr(simulate_module, "sample_successor", spy)
    simulate(FlakyTramMDP(), FixedPolicy(LECTURE_PI_STAR), num_trials=1, seed=7)
    assert states and states[0] != random.Random(7).getstate()
