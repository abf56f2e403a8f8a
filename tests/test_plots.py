"""Plots: the moving average behind the learning curves, and what each plotting function draws."""

import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib.patches import Circle
from matplotlib.text import Annotation

from rlcourse import FlakyTramMDP
from rlcourse.plots import moving_average, plot_flaky_tram, plot_learning_curve, plot_values


@pytest.fixture
def ax():
    """A fresh Axes, closed again after the test."""
    fig, ax = plt.subplots()
    yield ax
    plt.close(fig)


def labels(ax):
    """The texts of the legend of `ax`."""
    return [text.get_text() for text in ax.get_legend().get_texts()]


def test_moving_average_by_hand():
    """Window 3 over (1, 2, 3, 4, 5, 6): the first two entries average what there is so far,
    then each is the mean of the last three: 1, 1.5, 2, 3, 4, 5."""
    assert moving_average([1, 2, 3, 4, 5, 6], 3).tolist() == [1.0, 1.5, 2.0, 3.0, 4.0, 5.0]


def test_moving_average_window_one_is_the_data():
    """With window 1 every value is its own mean."""
    values = [-5.0, -7.0, -4.0]
    assert moving_average(values, 1).tolist() == values


def test_moving_average_window_longer_than_the_data():
    """A window longer than the data gives the running mean: (-4, -6, -5) -> -4, -5, -5."""
    assert moving_average([-4, -6, -5], 50).tolist() == [-4.0, -5.0, -5.0]


def test_moving_average_of_nothing():
    """No utilities give an empty curve, not an error."""
    assert moving_average([], 10).shape == (0,)


@pytest.mark.parametrize("window", [0, -3])
def test_moving_average_window_must_be_positive(window):
    """A window below 1 is refused with a message that shows it."""
    with pytest.raises(ValueError, match=f"window must be at least 1, got {window}"):
        moving_average([1.0, 2.0], window)


def test_learning_curve_draws_average_dots_and_optimum(ax):
    """One learning curve: a line with the moving average, a scatter of the raw utilities, and the
    dashed optimal value; all three in a legend of two entries (the dots are unlabelled)."""
    utilities = [-5.0, -4.0, -6.0, -3.0]
    returned = plot_learning_curve(utilities, optimal_value=-38 / 9, window=2, label="SARSA", ax=ax)
    assert returned is ax
    average, optimum = ax.get_lines()
    assert average.get_ydata().tolist() == [-5.0, -4.5, -5.0, -4.5]
    assert average.get_xdata().tolist() == [1, 2, 3, 4]
    assert list(optimum.get_ydata()) == [-38 / 9, -38 / 9]
    assert optimum.get_linestyle() == "--"
    assert len(ax.collections) == 1 and len(ax.collections[0].get_offsets()) == 4
    assert labels(ax) == ["SARSA (mean of last 2)", "optimal value"]
    assert (ax.get_xlabel(), ax.get_ylabel()) == ("trial", "utility")


def test_learning_curves_share_one_optimal_line(ax):
    """Two agents on the same Axes: two curves, two scatters, and the optimal value drawn only once."""
    plot_learning_curve([-5.0, -4.0], optimal_value=-38 / 9, label="SARSA", ax=ax)
    plot_learning_curve([-6.0, -4.5], optimal_value=-38 / 9, label="Q-learning", ax=ax)
    line_labels = [line.get_label() for line in ax.get_lines()]
    assert line_labels.count("optimal value") == 1
    assert len(ax.get_lines()) == 3
    assert len(ax.collections) == 2
    assert labels(ax) == ["SARSA (mean of last 50)", "optimal value", "Q-learning (mean of last 50)"]


def test_learning_curve_without_optimum(ax):
    """Without optimal_value only the agent's curve and its dots are drawn."""
    plot_learning_curve([-5.0, -4.0, -6.0], ax=ax)
    assert len(ax.get_lines()) == 1
    assert labels(ax) == ["agent (mean of last 50)"]


def test_learning_curve_draws_on_the_current_axes_by_default(ax):
    """Without ax= the curve goes onto the current Axes (plt.gca())."""
    plt.sca(ax)
    assert plot_learning_curve([-5.0, -4.0]) is ax
    assert len(ax.get_lines()) == 1


def test_values_next_to_v_star(ax):
    """plot_values with V*: two bar groups (estimate, V*), one bar per state with the given heights, ticks named
    after the states, and a zero line."""
    estimate = {1: -4.0, 2: -3.5, 3: -2.0}
    v_star = {1: -38 / 9, 2: -29 / 9, 3: -20 / 9}
    assert plot_values(estimate, v_star, ax=ax) is ax
    assert len(ax.containers) == 2
    estimate_bars, v_star_bars = ax.containers
    assert [bar.get_height() for bar in estimate_bars] == [-4.0, -3.5, -2.0]
    assert [bar.get_height() for bar in v_star_bars] == pytest.approx([-38 / 9, -29 / 9, -20 / 9])
    assert len(ax.patches) == 6
    for left, right in zip(estimate_bars, v_star_bars):  # side by side, not on top of each other
        assert left.get_x() + left.get_width() == pytest.approx(right.get_x())
    assert [t.get_text() for t in ax.get_xticklabels()] == ["1", "2", "3"]
    assert labels(ax) == ["estimate", "V* (value iteration)"]
    assert [list(line.get_ydata()) for line in ax.get_lines()] == [[0, 0]]


def test_values_alone(ax):
    """plot_values without V*: one bar per state, in the order of the dict."""
    plot_values({1: -5.0, 2: -4.0, 3: -3.0, 4: -2.0}, label="V^walk", ax=ax)
    (bars,) = ax.containers
    assert [bar.get_height() for bar in bars] == [-5.0, -4.0, -3.0, -2.0]
    assert [t.get_text() for t in ax.get_xticklabels()] == ["1", "2", "3", "4"]
    assert labels(ax) == ["V^walk"]


def test_flaky_tram_picture(ax):
    """The n = 6, p = 0.1 tram: six circles (the end state in its own colour), five walk arrows, three tram arcs
    and three failure loops, the locations numbered, and no axes."""
    assert plot_flaky_tram(FlakyTramMDP(6, 0.1), ax) is ax
    circles = [patch for patch in ax.patches if isinstance(patch, Circle)]
    assert [circle.center for circle in circles] == [(s, 0) for s in range(1, 7)]
    colours = [tuple(circle.get_facecolor()) for circle in circles]
    assert len(set(colours[:5])) == 1 and colours[5] != colours[0]
    arrows = [text for text in ax.texts if isinstance(text, Annotation)]
    assert len(arrows) == 5 + 3 + 3
    words = [text.get_text() for text in ax.texts if not isinstance(text, Annotation)]
    assert all(str(s) in words for s in range(1, 7))
    assert sum(w.startswith("walk") for w in words) == 5
    assert words.count("tram −2, p=0.9") == 3
    assert words.count("fails, p=0.1") == 3
    assert {"start", "end"} <= set(words)
    assert not ax.axison


def test_reliable_tram_picture_has_no_failure_loops(ax):
    """With p = 0 the tram never fails, so no failure loops or labels are drawn; n = 8 has four tram arcs."""
    plot_flaky_tram(FlakyTramMDP(8, 0.0), ax)
    assert sum(isinstance(p, Circle) for p in ax.patches) == 8
    assert sum(isinstance(t, Annotation) for t in ax.texts) == 7 + 4
    words = [t.get_text() for t in ax.texts]
    assert words.count("tram −2, p=1") == 4
    assert not any(w.startswith("fails") for w in words)


def test_tram_picture_fits_in_its_axes(ax):
    """Every circle of an n = 12 tram lies inside the limits the function sets, and so does the highest arc label."""
    plot_flaky_tram(FlakyTramMDP(12, 0.2), ax)
    (x_low, x_high), (y_low, y_high) = ax.get_xlim(), ax.get_ylim()
    for circle in (p for p in ax.patches if isinstance(p, Circle)):
        x, y = circle.center
        assert x_low < x - circle.radius and x + circle.radius < x_high
        assert y_low < y - circle.radius and y + circle.radius < y_high
    label_heights = [t.get_position()[1] for t in ax.texts if t.get_text().startswith("tram")]
    assert max(label_heights) < y_high


def test_figures_render(ax):
    """All three plots survive an actual draw of the figure (what the book build does)."""
    plot_flaky_tram(FlakyTramMDP(6, 0.1), ax)
    fig, (left, right) = plt.subplots(1, 2)
    try:
        plot_learning_curve(np.linspace(-8, -4, 200), optimal_value=-38 / 9, ax=left)
        plot_values({1: -4.0, 2: -3.0}, {1: -38 / 9, 2: -29 / 9}, ax=right)
        for figure in (ax.figure, fig):
            figure.canvas.draw()
    finally:
        plt.close(fig)
