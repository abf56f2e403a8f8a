"""Hidden tests of ps4_control_variates, the parts `estimators` and `control_variate`.

The exact mean, and the sample mean and sample variance of many draws of each estimator
(one round trip per batch, through the notebook's locked `draw_samples`) against the
estimator's exact mean and variance, computed by enumerating its outcomes
(ps4_moments.py); one seed gives one sample.
"""

from __future__ import annotations

import random

from ..replies import FINITE_NUMBER
from ..session import Session
from .common import close, expect
from .ps4_moments import (
    check_estimator,
    check_same_seed,
    control_variate_outcomes,
    noisy_outcomes,
    probabilities,
    single_outcomes,
    two_sample_outcomes,
)

# "A number" is any real scalar, a 0-d torch tensor included, and torch computes in float32
# unless told otherwise: a true mean (or an estimator's value) agrees with the exact one to
# float32 precision, 1e-5 relative to its size. The bugs it catches are off by 1e-2 or more.
FLOAT32_TOLERANCE = 1e-5
LECTURE_POINTS = [-4.0, -6.0, 6.0, 8.0]
LECTURE_OFFSETS = [-6.0, -6.0, 6.0, 6.0]

# Configurations every grading uses, whatever its seed, each chosen so that a named bug is
# far outside a window of ps4_moments.Z standard errors (false alarm: see ps4_moments.Z).
# Miss rates: in the configuration named, the buggy estimator's expected sample mean (or
# variance) is d of its own standard errors outside the window of that check (d from the
# bug's exact moments, enumerated as check_estimator enumerates the correct one's); under
# the normal approximation it passes with probability Phi(-d), and the part (which needs
# every check) with no more. d = inf: the bug's value is constant, and outside.
#   single_sample: weights not normalised (u = rng.random()): inf (third, mean); an index drawn
#     uniformly: inf (third, variance); two_sample_mean: not normalised: inf; uniform: 94 (third,
#     mean); the pair without replacement: inf (third, mean); one index for both: 259 (second,
#     variance); summed, not halved: inf (fourth); noisy_sample: noise of variance 1/3
#     (uniform(-1, 1)): 283, 1/4 (N(0, 0.5^2)): 272, 4 (N(0, 2^2)): 73, 0.81 (N(0, 0.9^2)): 14.8,
#     none: inf (all fourth, variance); weights not normalised: 1759 (third, variance).
# So each is missed with probability below Phi(-14.8) < 1e-49; the skewness of these
# statistics (below 3) cannot move a normal tail that far out by the factor 1e40 that would
# matter. (The noise variance is held to 1 +- 0.07 in the fourth: any error above 0.15 is caught.)
ESTIMATOR_CONFIGURATIONS = [
    (LECTURE_POINTS, [0.1] * 4),  # the lecture's weights: they sum to 0.4, not 1
    (LECTURE_POINTS, [0.1, 0.4, 0.2, 0.3]),  # the 2026 edition's weights
    ([0.0, 10.0], [1.0, 3.0]),  # uneven weights: an index drawn uniformly shows
    ([2.5, 2.5, 2.5], [0.5, 1.0, 1.5]),  # equal points: the noise is all the variance
]


def random_configuration(rng: random.Random) -> tuple[list, list]:
    """Random points, and weights that do not sum to 1."""
    size = rng.randint(3, 6)
    points = [float(rng.randint(-9, 9)) for _ in range(size)]
    weights = [round(rng.uniform(0.2, 3.0), 2) for _ in range(size)]
    return points, weights


def check_estimators(student: Session, reference: Session, rng: random.Random) -> None:
    """true_mean to float32 precision (any real scalar); single_sample, two_sample_mean
    and noisy_sample unbiased with the variance of independent draws, and fixed by the seed."""
    configurations = ESTIMATOR_CONFIGURATIONS + [random_configuration(rng)]
    for points, weights in configurations:
        got = student.function("true_mean", points, weights, returns=FINITE_NUMBER)
        want = sum(x * p for x, p in zip(points, probabilities(weights)))
        expect(
            close(got, want, FLOAT32_TOLERANCE),
            (
                f"true_mean({points}, {weights}) returned {float(got):.10g}; it should be {want:.10g}, the sum of "
                "x_i * p_i with p_i = weights[i] / sum(weights)"
            ),
        )
    for name, outcomes in (
        ("single_sample", single_outcomes),
        ("two_sample_mean", two_sample_outcomes),
        ("noisy_sample", noisy_outcomes),
    ):
        check_same_seed(student, name, [LECTURE_POINTS, [0.1] * 4], rng)
        for points, weights in configurations:
            check_estimator(student, name, [points, weights], outcomes(points, weights), rng)


# As above, for control_variate_sample (every grading uses these three): the offsets' mean
# not added back, x_I - c_I: d = 1436 (second, mean: E[c] = 10); E[c] computed without
# normalising the weights (sum w_i c_i = 4, not 10): 842 (third, mean); the deviation added,
# x_I + (c_I - E[c]): 1008 (second, variance); c taken at another, independent index: 139
# (second, variance); weights not normalised in sampling: 97 (first, mean); an index drawn
# uniformly: inf (second, variance). Each missed with probability below Phi(-97) < 1e-2000.
CONTROL_VARIATE_CONFIGURATIONS = [
    (LECTURE_POINTS, [0.1] * 4, LECTURE_OFFSETS),  # the lecture's: variance 37 -> 1
    (LECTURE_POINTS, [0.1, 0.4, 0.2, 0.3], [c + 10.0 for c in LECTURE_OFFSETS]),  # offsets of mean 10
    (LECTURE_POINTS, [0.1] * 4, [c + 10.0 for c in LECTURE_OFFSETS]),  # mean 10, weights summing to 0.4
]


def check_control_variate(student: Session, reference: Session, rng: random.Random) -> None:
    """x_I - (c_I - E[c]): unbiased, with the variance of x - c, for offsets of any mean
    and weights of any sum, and fixed by the seed."""
    points, weights = random_configuration(rng)
    configurations = CONTROL_VARIATE_CONFIGURATIONS + [
        (points, weights, [x + float(rng.randint(-3, 3)) - 2.0 for x in points]),
        (points, weights, [float(rng.randint(-5, 5)) for _ in points]),
    ]
    check_same_seed(student, "control_variate_sample", [LECTURE_POINTS, [0.1] * 4, [1.0, -2.0, 3.0, 0.0]], rng)
    for points, weights, offsets in configurations:
        check_estimator(
            student,
            "control_variate_sample",
            [points, weights, offsets],
            control_variate_outcomes(points, weights, offsets),
            rng,
        )
