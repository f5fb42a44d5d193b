"""Intervals: Wilson's score interval against its closed form, the paired bootstrap."""

import math

import numpy as np
import pytest

from dpl_aug_env.stats import (
    bootstrap_ratio_interval,
    format_rate,
    success_summary,
    wilson_interval,
)


def _wilson_closed_form(k, n, z=1.959963984540054):
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return centre - half, centre + half


@pytest.mark.parametrize(("k", "n"), [(18, 20), (0, 20), (20, 20), (49, 50), (1, 3), (50, 100)])
def test_wilson_matches_its_closed_form(k, n):
    low, high = wilson_interval(k, n)
    expected = _wilson_closed_form(k, n)
    assert low == pytest.approx(expected[0], abs=1e-12)
    assert high == pytest.approx(expected[1], abs=1e-12)
    assert 0 <= low <= k / n <= high <= 1


def test_wilson_known_value_and_errors():
    low, high = wilson_interval(18, 20)
    assert (round(100 * low), round(100 * high)) == (70, 97)
    for k, n in ((3, 2), (-1, 5), (1, 0), (1.5, 4)):
        with pytest.raises(ValueError):
            wilson_interval(k, n)
    assert format_rate(0.9, [0.699, 0.972]) == "90 % [70, 97]"
    summary = success_summary([True] * 18 + [False] * 2)
    assert summary["success_rate"] == 0.9 and summary["episodes"] == 20
    with pytest.raises(ValueError):
        success_summary([])


def test_paired_bootstrap_covers_the_ratio_and_sees_pairing():
    rng = np.random.default_rng(0)
    base = rng.uniform(1.0, 3.0, size=30)
    treated = 0.7 * base * rng.normal(1.0, 0.02, size=30)
    low, high = bootstrap_ratio_interval(treated, base)
    estimate = treated.mean() / base.mean() - 1
    assert low < estimate < high
    assert -0.32 < low and high < -0.28  # pairing removes the spread between episodes
    assert bootstrap_ratio_interval([1.0], [2.0]) is None
    assert bootstrap_ratio_interval([1.0, 1.0], [2.0, 2.0]) is None
    with pytest.raises(ValueError):
        bootstrap_ratio_interval([1.0, 2.0], [1.0])
