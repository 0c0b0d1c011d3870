"""wmrlab.vision.order_stats: the compiled quartiles and medians of the edge fits, against their
definitions and numpy."""

from __future__ import annotations

import math

import numpy as np
import pytest

from wmrlab.vision.order_stats import median, percentile


def test_percentile_follows_the_rank_rule():
    # 1..9 (any order): q = 25 -> rank 3 -> 3; q = 75 -> 7; q = 30 -> rank 3.4 -> 3.4.
    a = np.arange(9, 0, -1, dtype=float)
    assert percentile(a, 25.0) == 3.0
    assert percentile(a, 75.0) == 7.0
    assert percentile(a, 30.0) == pytest.approx(3.4, abs=1e-12)
    assert percentile(a, 0.0) == 1.0 and percentile(a, 100.0) == 9.0
    assert percentile(np.array([5.0]), 25.0) == 5.0
    assert math.isnan(percentile(np.array([1.0, math.nan, 2.0]), 25.0))
    assert math.isnan(percentile(np.empty(0), 25.0))


def test_median_of_odd_and_even_counts():
    assert median(np.array([3.0, 1.0, 2.0])) == 2.0
    assert median(np.array([4.0, 1.0, 3.0, 2.0])) == 2.5
    assert median(np.array([7.0])) == 7.0
    assert math.isnan(median(np.array([1.0, math.nan])))
    assert math.isnan(median(np.empty(0)))


def test_both_agree_with_numpy_on_random_samples():
    rng = np.random.default_rng(3)
    for n in (2, 3, 17, 40, 64, 101):
        x = rng.normal(100.0, 40.0, n)
        x[: n // 5] = x[n - 1]  # ties
        assert median(x) == np.median(x)
        for q in (0.0, 12.5, 25.0, 50.0, 75.0, 100.0):
            assert percentile(x, q) == pytest.approx(np.percentile(x, q), rel=1e-14, abs=1e-12)
