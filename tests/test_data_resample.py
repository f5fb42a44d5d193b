"""Resampling to the dataset period: the grid rule on known trajectories (no env needed)."""

import math

import numpy as np
import pytest

from dpl_aug_env.data import (
    frames_per_dataset_period,
    grid_indices,
    observations_per_dataset_period,
)

TICK = 0.005


def _wrapper_times(speed: float, steps: int, policy_period: float = 0.1) -> np.ndarray:
    """Observation instants of the speed wrapper: whole ticks, the remainder carried."""
    waypoint = policy_period / speed
    ticks = [math.floor(k * waypoint / TICK + 1e-9) for k in range(steps + 1)]
    return np.array(ticks) * TICK


def test_2x_keeps_every_second_observation_of_a_known_trajectory():
    times = _wrapper_times(2.0, 40)  # 50 ms apart, 2 s
    trajectory = np.sin(2 * np.pi * 0.7 * times)[:, None] * np.array([1.0, -2.0])
    index = grid_indices(times, 0.1, TICK / 2)
    np.testing.assert_array_equal(index, np.arange(0, 41, 2))
    resampled = trajectory[index]
    grid = np.arange(21) * 0.1
    np.testing.assert_allclose(resampled[:, 0], np.sin(2 * np.pi * 0.7 * grid), atol=1e-12)
    np.testing.assert_allclose(resampled[:, 1], -2 * np.sin(2 * np.pi * 0.7 * grid), atol=1e-12)


def test_3x_with_fractional_tick_counts_lands_on_the_grid():
    times = _wrapper_times(3.0, 30)  # steps of 6 or 7 ticks
    steps = np.diff(np.round(times / TICK)).astype(int)
    assert set(steps) == {6, 7}
    index = grid_indices(times, 0.1, TICK / 2)
    np.testing.assert_array_equal(index, np.arange(0, 31, 3))
    np.testing.assert_allclose(times[index], np.arange(11) * 0.1, atol=1e-12)


def test_accumulated_float_error_is_tolerated_and_tail_dropped():
    times = np.cumsum(np.r_[0.0, np.full(25, 0.05)])  # 1.25 s, float sums
    index = grid_indices(times, 0.1, TICK / 2)
    assert len(index) == 13  # 0.0 .. 1.2 s; the last 50 ms have no dataset frame
    assert index[-1] == 24


def test_grid_without_samples_is_refused():
    times = np.arange(0, 21) * (0.1 / 1.5)  # 1.5x: 66.7 ms apart
    with pytest.raises(ValueError, match="no sample within"):
        grid_indices(times, 0.1, TICK / 2)


@pytest.mark.parametrize(
    ("times", "message"),
    [
        (np.array([]), r"times must be a non-empty 1-D array, got shape \(0,\)"),
        (np.array([0.0, 0.2, 0.1]), "times must be non-decreasing"),
        (np.array([0.05, 0.1]), r"the first sample must be at t = 0 \(the reset\)"),
        (np.zeros((2, 2)), r"times must be a non-empty 1-D array, got shape \(2, 2\)"),
    ],
)
def test_bad_times_are_refused(times, message):
    with pytest.raises(ValueError, match=message):
        grid_indices(times, 0.1, TICK / 2)


def test_observations_per_dataset_period_is_none_between_steps():
    assert observations_per_dataset_period(0.1, 0.1, 2.0, TICK) == 2
    assert observations_per_dataset_period(0.1, 0.1, 1.5, TICK) is None  # 66.7 ms steps
    assert observations_per_dataset_period(0.1, 0.1, 0.5, TICK) is None  # 200 ms steps
    with pytest.raises(ValueError, match="control periods"):
        observations_per_dataset_period(0.1025, 0.1, 1.5, TICK)
    with pytest.raises(ValueError, match="positive"):
        observations_per_dataset_period(0.1, 0.1, 0.0, TICK)


def test_frames_per_dataset_period():
    assert frames_per_dataset_period(0.1, 0.1, 1.0, TICK) == 1
    assert frames_per_dataset_period(0.1, 0.1, 2.0, TICK) == 2
    assert frames_per_dataset_period(0.1, 0.1, 3.0, TICK) == 3
    assert frames_per_dataset_period(0.2, 0.1, 0.5, TICK) == 1
    with pytest.raises(ValueError, match="choose speed"):
        frames_per_dataset_period(0.1, 0.1, 1.5, TICK)
    with pytest.raises(ValueError, match="choose speed"):
        frames_per_dataset_period(0.1, 0.1, 0.5, TICK)
    with pytest.raises(ValueError, match="control periods"):
        frames_per_dataset_period(0.1025, 0.1, 1.0, TICK)
    with pytest.raises(ValueError, match="positive"):
        frames_per_dataset_period(0.1, 0.1, float("nan"), TICK)
