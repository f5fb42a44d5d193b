"""Intervals for the figures the package reports: success rates and relative changes.

* :func:`wilson_interval`: the 95 % Wilson score interval of a success rate
  (``scipy.stats.binomtest(...).proportion_ci(method="wilson")``). With 20 episodes one episode
  is 5 points; the interval says what the seeds can tell apart.
* :func:`bootstrap_ratio_interval`: a bootstrap interval of ``mean(x) / mean(y) - 1`` over
  episodes, for reductions such as "MPC cuts mean jerk by 57 %" (``scipy.stats.bootstrap``).
* :func:`paired_success_test`: two policies on the same seeds, the exact McNemar test on the
  seeds where only one of them succeeds (``scipy.stats.binomtest``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

CONFIDENCE = 0.95
"""Confidence level of every interval the package reports."""


def wilson_interval(successes: int, trials: int, confidence: float = CONFIDENCE) -> list[float]:
    """Return the Wilson score interval ``[low, high]`` of ``successes / trials``.

    Parameters
    ----------
    successes : int
        Successful episodes (0 <= successes <= trials).
    trials : int
        Episodes (>= 1).
    confidence : float
        Confidence level in (0, 1).

    Raises
    ------
    ValueError
        For counts out of range.
    """
    from scipy.stats import binomtest

    if isinstance(trials, bool) or int(trials) != trials or trials < 1:
        raise ValueError(f"trials must be an int >= 1, got {trials!r}")
    if int(successes) != successes or not 0 <= successes <= trials:
        raise ValueError(f"successes must be an int in [0, {trials}], got {successes!r}")
    if not 0 < confidence < 1:
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")
    ci = binomtest(int(successes), int(trials)).proportion_ci(
        confidence_level=confidence, method="wilson"
    )
    return [float(ci.low), float(ci.high)]


def success_summary(successes: Sequence[bool]) -> dict[str, float | list[float] | int]:
    """Return ``success_rate``, ``success_ci95`` and ``episodes`` of per-episode outcomes."""
    flags = [bool(s) for s in successes]
    if not flags:
        raise ValueError("no episodes: a success rate needs at least one")
    k = sum(flags)
    return {
        "success_rate": k / len(flags),
        "success_ci95": wilson_interval(k, len(flags)),
        "episodes": len(flags),
    }


def paired_success_test(first: Sequence[bool], second: Sequence[bool]) -> dict[str, float | int]:
    """Compare two policies' outcomes on the same seeds (exact McNemar test).

    Parameters
    ----------
    first, second : sequence of bool
        Per-seed success of each policy, in the same seed order (equal lengths, >= 1).

    Returns
    -------
    dict
        ``episodes``, ``both``, ``first_only``, ``second_only``, ``neither`` (seed counts) and
        ``p_value``: two-sided, the probability of a split of the discordant seeds at least as
        uneven as this one if the two policies succeeded equally often (1.0 with no
        discordant seed). A small p says the seeds tell the two apart; a large one does not say
        they are equal.

    Raises
    ------
    ValueError
        For sequences of different lengths or empty ones.
    """
    from scipy.stats import binomtest

    a, b = [bool(x) for x in first], [bool(x) for x in second]
    if len(a) != len(b):
        raise ValueError(f"paired outcomes need equal lengths, got {len(a)} and {len(b)}")
    if not a:
        raise ValueError("no episodes: a paired test needs at least one seed")
    first_only = sum(x and not y for x, y in zip(a, b, strict=True))
    second_only = sum(y and not x for x, y in zip(a, b, strict=True))
    both = sum(x and y for x, y in zip(a, b, strict=True))
    discordant = first_only + second_only
    p_value = binomtest(first_only, discordant, 0.5).pvalue if discordant else 1.0
    return {
        "episodes": len(a),
        "both": both,
        "first_only": first_only,
        "second_only": second_only,
        "neither": len(a) - both - discordant,
        "p_value": float(p_value),
    }


def bootstrap_difference_interval(
    first: Sequence[bool],
    second: Sequence[bool],
    confidence: float = CONFIDENCE,
    resamples: int = 9999,
    seed: int = 0,
) -> list[float] | None:
    """Bootstrap interval of ``mean(second) - mean(first)``, the seeds resampled in pairs.

    For two policies' outcomes on the same seeds: the interval on their difference in success
    rate (a fraction; ``0.05`` is 5 points), from the seeds' paired resamples
    (``scipy.stats.bootstrap``, ``paired=True``, percentile method, which stays defined when
    the outcomes are binary).

    Parameters
    ----------
    first, second : sequence of bool
        Per-seed success, the same seeds in the same order.
    confidence, resamples, seed
        As :func:`bootstrap_ratio_interval`.

    Returns
    -------
    list of float or None
        ``[low, high]``; None with fewer than 2 seeds or no seed on which the two differ (the
        difference is then exactly 0 on these seeds, with nothing to resample).

    Raises
    ------
    ValueError
        For sequences of different lengths.
    """
    from scipy.stats import bootstrap

    a = np.asarray([bool(x) for x in first], dtype=np.float64)
    b = np.asarray([bool(x) for x in second], dtype=np.float64)
    if a.shape != b.shape:
        raise ValueError(f"paired outcomes need equal lengths, got {a.size} and {b.size}")
    if a.size < 2 or np.array_equal(a, b):
        return None

    def statistic(x: np.ndarray, y: np.ndarray, axis: int = -1) -> np.ndarray:
        return np.mean(y, axis=axis) - np.mean(x, axis=axis)

    result = bootstrap((a, b), statistic, paired=True, vectorized=True,
                       confidence_level=confidence, n_resamples=resamples,
                       method="percentile", random_state=np.random.default_rng(seed))  # fmt: skip
    low, high = result.confidence_interval
    return [float(low), float(high)]


def format_rate(rate: float, interval: Sequence[float] | None) -> str:
    """``90 % [74, 97]``: a rate and its interval in percent."""
    if interval is None:
        return f"{100 * rate:.0f} %"
    return f"{100 * rate:.0f} % [{100 * interval[0]:.0f}, {100 * interval[1]:.0f}]"


def format_count(flags: Sequence[bool]) -> str | None:
    """``9 of 100, 9 % [5, 16]``: how many ``flags`` are true, with the Wilson 95 % interval.

    Returns None for no flags.
    """
    if len(flags) == 0:
        return None
    k, n = sum(bool(flag) for flag in flags), len(flags)
    return f"{k} of {n}, {format_rate(k / n, wilson_interval(k, n))}"


def bootstrap_ratio_interval(
    treatment: Sequence[float],
    baseline: Sequence[float],
    confidence: float = CONFIDENCE,
    resamples: int = 9999,
    seed: int = 0,
) -> list[float] | None:
    """Bootstrap interval of ``mean(treatment) / mean(baseline) - 1``, paired by episode.

    The episodes of both conditions share their seeds, so they are resampled together (the
    percentile-BCa interval of ``scipy.stats.bootstrap`` with ``paired=True``).

    Parameters
    ----------
    treatment, baseline : sequence of float
        One value per episode, same length and order (the same seeds); NaN pairs are dropped.
    confidence : float
        Confidence level.
    resamples : int
        Bootstrap resamples.
    seed : int
        Seed of the resampling.

    Returns
    -------
    list of float or None
        ``[low, high]``; None with fewer than 2 usable pairs or a degenerate sample.
    """
    from scipy.stats import bootstrap

    x = np.asarray(treatment, dtype=np.float64)
    y = np.asarray(baseline, dtype=np.float64)
    if x.shape != y.shape or x.ndim != 1:
        raise ValueError(
            f"treatment and baseline must be 1-D of one length, got {x.shape}, {y.shape}"
        )
    keep = np.isfinite(x) & np.isfinite(y)
    x, y = x[keep], y[keep]
    if x.size < 2 or (np.all(x == x[0]) and np.all(y == y[0])):
        return None

    def statistic(a: np.ndarray, b: np.ndarray, axis: int = -1) -> np.ndarray:
        return np.mean(a, axis=axis) / np.mean(b, axis=axis) - 1.0

    result = bootstrap(
        (x, y),
        statistic,
        paired=True,
        vectorized=True,
        confidence_level=confidence,
        n_resamples=resamples,
        method="BCa",
        random_state=np.random.default_rng(seed),
    )
    low, high = result.confidence_interval
    if not (np.isfinite(low) and np.isfinite(high)):
        return None
    return [float(low), float(high)]


__all__ = [
    "CONFIDENCE",
    "bootstrap_difference_interval",
    "bootstrap_ratio_interval",
    "format_count",
    "format_rate",
    "success_summary",
    "wilson_interval",
]
