"""Intervals: Wilson's score interval against its closed form, the paired bootstrap, McNemar."""

import math

import numpy as np
import pytest

from dpl_aug_env.stats import (
    bootstrap_difference_interval,
    bootstrap_ratio_interval,
    format_rate,
    paired_success_test,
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
    for k, n, message in (
        (3, 2, r"successes must be an int in \[0, 2\], got 3"),
        (-1, 5, r"successes must be an int in \[0, 5\], got -1"),
        (1, 0, "trials must be an int >= 1, got 0"),
        (1.5, 4, r"successes must be an int in \[0, 4\], got 1.5"),
    ):
        with pytest.raises(ValueError, match=message):
            wilson_interval(k, n)
    assert format_rate(0.9, [0.699, 0.972]) == "90 % [70, 97]"
    summary = success_summary([True] * 18 + [False] * 2)
    assert summary["success_rate"] == 0.9 and summary["episodes"] == 20
    with pytest.raises(ValueError, match="no episodes: a success rate needs at least one"):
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
    with pytest.raises(ValueError, match="treatment and baseline must be 1-D of one length"):
        bootstrap_ratio_interval([1.0, 2.0], [1.0])


def _mcnemar_by_counting(first_only, second_only):
    """Two-sided exact McNemar p from the binomial(n, 1/2) law, summed by hand."""
    n = first_only + second_only
    tail = sum(math.comb(n, i) for i in range(min(first_only, second_only) + 1)) / 2**n
    return min(1.0, 2 * tail)


@pytest.mark.parametrize(("first_only", "second_only"), [(26, 0), (3, 1), (4, 1), (5, 5), (0, 7)])
def test_paired_test_counts_the_seeds_and_matches_the_binomial_law(first_only, second_only):
    both, neither = 6, 9
    first = [True] * both + [True] * first_only + [False] * second_only + [False] * neither
    second = [True] * both + [False] * first_only + [True] * second_only + [False] * neither
    result = paired_success_test(first, second)
    assert (result["both"], result["first_only"], result["second_only"], result["neither"]) == (
        both, first_only, second_only, neither
    )  # fmt: skip
    assert result["episodes"] == len(first)
    assert result["p_value"] == pytest.approx(_mcnemar_by_counting(first_only, second_only))
    swapped = paired_success_test(second, first)
    assert swapped["p_value"] == pytest.approx(result["p_value"])


def test_paired_test_without_discordant_seeds_and_its_errors():
    assert paired_success_test([True, False], [True, False])["p_value"] == 1.0
    with pytest.raises(ValueError, match="equal lengths"):
        paired_success_test([True], [True, False])
    with pytest.raises(ValueError, match="at least one seed"):
        paired_success_test([], [])


def _paired_wald(first_only, second_only, n):
    """Return the large-sample interval of a paired difference in proportions, by hand."""
    b, c = first_only / n, second_only / n
    se = math.sqrt((b + c - (c - b) ** 2) / n)
    return (c - b) - 1.96 * se, (c - b) + 1.96 * se


def test_the_paired_difference_interval_agrees_with_the_large_sample_one():
    both, first_only, second_only, neither = 250, 30, 70, 50  # 400 seeds
    first = [True] * both + [True] * first_only + [False] * second_only + [False] * neither
    second = [True] * both + [False] * first_only + [True] * second_only + [False] * neither
    low, high = bootstrap_difference_interval(first, second)
    assert low < 0.10 < high  # the observed difference, 40 of 400 seeds
    wald = _paired_wald(first_only, second_only, len(first))
    assert low == pytest.approx(wald[0], abs=0.012) and high == pytest.approx(wald[1], abs=0.012)
    # Swapping the sides flips the interval; the concordant seeds do not move it.
    flipped = bootstrap_difference_interval(second, first)
    assert flipped == pytest.approx([-high, -low], abs=0.01)


def test_the_paired_difference_interval_without_discordant_seeds_and_its_errors():
    assert bootstrap_difference_interval([True, False], [True, False]) is None
    assert bootstrap_difference_interval([True], [False]) is None
    with pytest.raises(ValueError, match="equal lengths"):
        bootstrap_difference_interval([True], [True, False])
