"""Pictures for the course: learning curves, value tables, and the flaky tram itself."""

from __future__ import annotations

from typing import Mapping, Sequence

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from matplotlib.patches import Circle

from .mdp import FlakyTramMDP, State


def moving_average(values: Sequence[float], window: int) -> np.ndarray:
    """The mean of each run of `window` consecutive values (shorter at the start):
    element t is the mean of values[max(0, t - window + 1) .. t]."""
    if window < 1:
        raise ValueError(f"window must be at least 1, got {window}")
    values = np.asarray(values, dtype=float)
    cumulative = np.concatenate([[0.0], np.cumsum(values)])
    ends = np.arange(1, len(values) + 1)
    starts = np.maximum(0, ends - window)
    return (cumulative[ends] - cumulative[starts]) / (ends - starts)


def plot_learning_curve(
    utilities: Sequence[float],
    optimal_value: float | None = None,
    *,
    window: int = 50,
    label: str = "agent",
    ax: Axes | None = None,
) -> Axes:
    """Plot the utility of each trial (faint dots), its moving average over `window`
    trials, and, if given, the optimal value V*(start) as a dashed line.

    Call it once per agent on the same `ax` to compare agents.
    """
    ax = ax or plt.gca()
    trials = np.arange(1, len(utilities) + 1)
    (line,) = ax.plot(trials, moving_average(utilities, window), label=f"{label} (mean of last {window})")
    ax.scatter(trials, utilities, s=4, alpha=0.15, color=line.get_color(), linewidths=0)
    if optimal_value is not None and not any(drawn.get_label() == "optimal value" for drawn in ax.get_lines()):
        ax.axhline(optimal_value, color="black", linestyle="--", linewidth=1, label="optimal value")
    ax.set_xlabel("trial")
    ax.set_ylabel("utility")
    ax.legend(loc="lower right")
    return ax


def plot_values(
    values: Mapping[State, float],
    optimal_values: Mapping[State, float] | None = None,
    *,
    label: str = "estimate",
    ax: Axes | None = None,
) -> Axes:
    """Bar chart of a value per state, next to V* per state if `optimal_values` is given."""
    ax = ax or plt.gca()
    states = list(optimal_values or values)
    positions = np.arange(len(states))
    width = 0.4 if optimal_values is not None else 0.8
    ax.bar(
        positions - (width / 2 if optimal_values is not None else 0), [values[s] for s in states], width, label=label
    )
    if optimal_values is not None:
        ax.bar(positions + width / 2, [optimal_values[s] for s in states], width, label="V* (value iteration)")
    ax.set_xticks(positions, [str(s) for s in states])
    ax.set_xlabel("state")
    ax.set_ylabel("value")
    ax.axhline(0, color="black", linewidth=0.5)
    ax.legend()
    return ax


def plot_flaky_tram(mdp: FlakyTramMDP, ax: Axes | None = None) -> Axes:
    """Draw the flaky tram: locations as circles, walk edges below, tram edges as arcs
    above (labelled with the probability that the tram works), and the failure loop."""
    ax = ax or plt.gca()
    n, p = mdp.num_locs, mdp.failure_prob
    radius = 0.28
    for s in mdp.states():
        end = mdp.is_end(s)
        ax.add_patch(Circle((s, 0), radius, facecolor="#d9ead3" if end else "#cfe2f3", edgecolor="black", zorder=3))
        ax.text(s, 0, str(s), ha="center", va="center", fontsize=12, zorder=4)
        if mdp.WALK in mdp.actions(s):
            ax.annotate(
                "",
                xy=(s + 1 - radius, 0),
                xytext=(s + radius, 0),
                arrowprops=dict(arrowstyle="-|>", color="tab:blue"),
            )
            ax.text(s + 0.5, -0.12, "walk\n−1", ha="center", va="top", fontsize=8, color="tab:blue")
        if mdp.TRAM in mdp.actions(s):
            ax.annotate(
                "",
                xy=(2 * s, radius),
                xytext=(s, radius),
                arrowprops=dict(arrowstyle="-|>", color="tab:red", connectionstyle="arc3,rad=-0.45"),
            )
            # arc3 puts the peak of the arc at rad / 2 of the distance above the chord
            ax.text(
                1.5 * s, radius + 0.225 * s + 0.04, f"tram −2, p={1 - p:g}", ha="center", fontsize=8, color="tab:red"
            )
            if p > 0:
                ax.annotate(
                    "",
                    xy=(s + 0.12, -radius),
                    xytext=(s - 0.12, -radius),
                    arrowprops=dict(arrowstyle="-|>", color="tab:red", linestyle=":", connectionstyle="arc3,rad=2.5"),
                )
                ax.text(s, -0.68, f"fails, p={p:g}", ha="center", va="top", fontsize=7, color="tab:red")
    ax.text(1 - radius - 0.08, 0, "start", ha="right", va="center", fontsize=9)
    ax.text(n + radius + 0.08, 0, "end", ha="left", va="center", fontsize=9)
    ax.set_xlim(0.1, n + 0.9)
    ax.set_ylim(-0.95, radius + 0.225 * (n // 2) + 0.3)
    ax.set_aspect("equal")
    ax.axis("off")
    return ax
