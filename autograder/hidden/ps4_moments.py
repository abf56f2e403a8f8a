"""Exact moments of ps4's estimators, and the check of a sample of one against them.

An estimator of the mean of `points` (with probabilities weights / sum(weights)) is a
discrete random number, plus independent normal noise for `noisy_sample`; its exact
mean, variance and fourth central moment come from enumerating its outcomes. A sample
of NUM_SAMPLES draws is then held to its exact mean and variance, Z standard errors each.
"""

from __future__ import annotations

import math
import random

from ..replies import FINITE_NUMBER, Returns, list_of
from ..session import Session
from .common import FREQUENCY_FALSE_ALARM, Failed, expect

# Draws per estimator and configuration, in one round trip each.
NUM_SAMPLES = 20000
# A sample mean (or sample variance) may be this many of its standard errors from the
# exact value. False alarm: under the normal approximation 7 standard errors are exceeded
# with probability 2.6e-12; with n = 20000 the skewness of these statistics (below 3 for
# all of them) changes that tail by at most a factor exp(z^3 skew / (6 sqrt n)) < 4
# (Cramér), so each check refuses a correct estimator with probability below 1.1e-11 and
# the 56 checks of a grading below 1e-9 together. Miss rates are stated next to the
# configurations (ps4_control_variates.py): each named bug is, in some configuration that
# every grading uses, at least 20 of its own standard errors outside the window.
Z = 7.0
assert 2 * 0.5 * math.erfc(Z / math.sqrt(2)) * 4 < FREQUENCY_FALSE_ALARM

# Draws compared between two runs with the same seed (the rule "take every random number
# from rng"). A correct estimator gives the same values (no false alarm); one that draws
# from the global `random` gives two independent runs, which agree on a draw with
# probability sum_v P(v)^2 <= max_v P(v): at most 0.25 for the arguments the parts use
# (four points of probability 1/4 with distinct values; 0 with noise), so on all
# SAME_SEED_SAMPLES draws with probability at most 0.25^40 < 1e-24 (its miss rate).
SAME_SEED_SAMPLES = 40


class Outcomes:
    """A discrete distribution (values with probabilities), plus optional independent
    standard normal noise: its exact mean, variance and fourth central moment."""

    def __init__(self, pairs, noise=False):
        self.pairs = [(float(v), float(p)) for v, p in pairs if p > 0]
        self.noise = noise

    def mean(self) -> float:
        return sum(p * v for v, p in self.pairs)

    def central(self, k: int) -> float:
        m = self.mean()
        return sum(p * (v - m) ** k for v, p in self.pairs)

    def variance(self) -> float:
        return self.central(2) + (1.0 if self.noise else 0.0)

    def fourth(self) -> float:
        if not self.noise:
            return self.central(4)
        # E[(Y + e)^4] for centred Y and e ~ N(0, 1) independent: E Y^4 + 6 E Y^2 + 3.
        return self.central(4) + 6 * self.central(2) + 3.0


def probabilities(weights):
    total = sum(weights)
    return [w / total for w in weights]


def single_outcomes(points, weights, *_):
    return Outcomes(zip(points, probabilities(weights)))


def two_sample_outcomes(points, weights, *_):
    p = probabilities(weights)
    return Outcomes(((points[i] + points[j]) / 2, p[i] * p[j]) for i in range(len(p)) for j in range(len(p)))


def noisy_outcomes(points, weights, *_):
    return Outcomes(zip(points, probabilities(weights)), noise=True)


def control_variate_outcomes(points, weights, offsets):
    p = probabilities(weights)
    offset_mean = sum(pi * c for pi, c in zip(p, offsets))
    return Outcomes(zip([x - c + offset_mean for x, c in zip(points, offsets)], p))


def describe_arguments(arguments) -> str:
    names = ("points", "weights", "offsets")
    return ", ".join(f"{name}={[round(v, 4) for v in values]}" for name, values in zip(names, arguments))


def draw(student: Session, name: str, arguments: list, count: int, seed: int) -> list:
    """`count` values of the estimator `name`, through the notebook's locked draw_samples."""
    samples = Returns(
        f"{count} finite numbers: {name}({describe_arguments(arguments)}, rng) must return a finite number every time",
        list_of(count, FINITE_NUMBER).accepts,
    )
    return student.function("draw_samples", name, arguments, count, seed, returns=samples)


def check_estimator(student: Session, name: str, arguments: list, outcomes: Outcomes, rng: random.Random) -> None:
    """Draw NUM_SAMPLES values of the estimator `name` and compare their mean and
    variance with the exact ones (an estimator of variance 0 must always give its mean)."""
    values = [float(v) for v in draw(student, name, arguments, NUM_SAMPLES, rng.randrange(2**31))]
    n = NUM_SAMPLES
    mean = math.fsum(values) / n
    variance = math.fsum((v - mean) ** 2 for v in values) / (n - 1)
    exact_mean, exact_variance = outcomes.mean(), outcomes.variance()
    call = f"{name}({describe_arguments(arguments)}, rng)"
    if exact_variance < 1e-12:  # every value is the mean, up to float32 rounding (a torch estimator's)
        other = next((v for v in values if abs(v - exact_mean) > 1e-5 * max(1.0, abs(exact_mean))), None)
        if other is not None:
            raise Failed(
                f"{call} always equals {exact_mean:.6g} here (its variance is 0), but it returned "
                f"other values, for example {other:.6g}"
            )
        return
    mean_error = Z * math.sqrt(exact_variance / n)
    expect(
        abs(mean - exact_mean) <= mean_error,
        (
            f"{n} values of {call} have a mean of {mean:.4f}; the estimator's exact mean is {exact_mean:.4f} (the true "
            f"mean of the points, since it must be unbiased), and a correct estimator lands within {mean_error:.4f} "
            "of it. "
            "Is every index drawn with probability weights[i] / sum(weights)?"
        ),
    )
    variance_error = Z * math.sqrt(max(outcomes.fourth() - exact_variance**2 * (n - 3) / (n - 1), 0.0) / n)
    expect(
        abs(variance - exact_variance) <= variance_error,
        (
            f"{n} values of {call} have a variance of {variance:.4f}; the estimator's exact variance is "
            f"{exact_variance:.4f}, and a correct estimator lands within {variance_error:.4f} of it"
            + (" (the noise must be standard normal: mean 0, variance 1)" if outcomes.noise else "")
        ),
    )


def check_same_seed(student: Session, name: str, arguments: list, rng: random.Random) -> None:
    """Two runs of draw_samples with one seed give the same values: the estimator takes
    every random number from its `rng` argument."""
    seed = rng.randrange(2**31)
    first, second = (draw(student, name, arguments, SAME_SEED_SAMPLES, seed) for _ in range(2))
    differ = next((i for i, (a, b) in enumerate(zip(first, second)) if float(a) != float(b)), None)
    if differ is not None:
        raise Failed(
            f"draw_samples({name!r}, ..., seed={seed}) gave different values in two runs ({float(first[differ]):.6g}, "
            f"then {float(second[differ]):.6g}, at draw {differ + 1}) for {describe_arguments(arguments)}: take every "
            "random number from the rng argument, never from the global random module"
        )
