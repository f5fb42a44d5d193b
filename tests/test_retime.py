"""Time-optimal retiming against closed-form optima, on holds, on bad input and on a dataset."""

import json
import sys

import minari
import numpy as np
import pytest

from dpl_aug_env.cli import main
from dpl_aug_env.data import DatasetError, collect
from dpl_aug_env.retime import dataset_time_optimal, time_optimal_timing
from dpl_aug_env.robot import arm_limits
from dpl_aug_env.smoothing.base import MissingDependencyError


def rest_to_rest(distance: float, vmax: float, amax: float) -> float:
    """Fastest time [s] over ``distance`` from rest to rest: trapezoid, or triangle if short."""
    if distance >= vmax**2 / amax:
        return distance / vmax + vmax / amax
    return 2.0 * np.sqrt(distance / amax)


@pytest.mark.parametrize("distance", [1.0, 0.1])  # a cruise phase, and none
def test_a_straight_move_takes_the_closed_form_time(distance):
    path = np.linspace(0.0, distance, 31)[:, None]
    timing = time_optimal_timing(path, 0.1, 0.8, 2.0)
    assert timing.duration == pytest.approx(rest_to_rest(distance, 0.8, 2.0), rel=2e-3)
    assert timing.original_duration == pytest.approx(3.0)
    assert timing.speedup == pytest.approx(3.0 / timing.duration)


def test_on_a_line_through_joint_space_each_limit_binds_where_it_is_tightest():
    distance = np.array([1.0, -0.3])
    path = np.linspace(0.0, 1.0, 41)[:, None] * distance
    vmax, amax = np.array([0.8, 0.1]), np.array([2.0, 2.0])
    timing = time_optimal_timing(path, 0.1, vmax, amax)
    # The joints move together (q = distance * u): u's speed is bound by joint 1 (0.1 / 0.3),
    # its acceleration by joint 0 (2.0 / 1.0).
    optimum = rest_to_rest(1.0, np.min(vmax / np.abs(distance)), np.min(amax / np.abs(distance)))
    assert timing.duration == pytest.approx(optimum, rel=2e-3)
    speed = np.abs(np.diff(path, axis=0)) / timing.segment_durations[:, None]
    assert np.all(speed <= vmax * (1 + 1e-3))


def test_holding_still_takes_no_time_and_the_times_never_go_back():
    move = np.linspace(0.0, 1.0, 21)
    held = np.concatenate([np.zeros(6), move, np.ones(9)])[:, None]
    bare = time_optimal_timing(move[:, None], 0.1, 0.8, 2.0)
    timing = time_optimal_timing(held, 0.1, 0.8, 2.0)
    assert timing.duration == pytest.approx(bare.duration, rel=1e-9)
    assert timing.waypoint_times.shape == (len(held),)
    assert np.all(timing.waypoint_times[:6] == 0.0)
    assert np.all(np.diff(timing.waypoint_times) >= 0.0)
    assert np.all(timing.waypoint_times[-9:] == timing.duration)
    still = time_optimal_timing(np.zeros((5, 3)), 0.1, 1.0, 1.0)
    assert still.duration == 0.0 and still.speedup == np.inf


def test_bad_input_is_refused_with_the_reason():
    path = np.linspace(0.0, 1.0, 5)[:, None]
    with pytest.raises(ValueError, match="shape"):
        time_optimal_timing(np.zeros(5), 0.1, 1.0, 1.0)
    with pytest.raises(ValueError, match="finite"):
        time_optimal_timing(np.array([[0.0], [np.nan]]), 0.1, 1.0, 1.0)
    with pytest.raises(ValueError, match="period"):
        time_optimal_timing(path, 0.0, 1.0, 1.0)
    with pytest.raises(ValueError, match="velocity_max"):
        time_optimal_timing(path, 0.1, [1.0, 1.0], 1.0)
    with pytest.raises(ValueError, match="acceleration_max"):
        time_optimal_timing(path, 0.1, 1.0, -1.0)
    with pytest.raises(ValueError, match="subdivisions"):
        time_optimal_timing(path, 0.1, 1.0, 1.0, subdivisions=0)


def test_a_missing_toppra_says_how_to_install_it(monkeypatch):
    monkeypatch.setitem(sys.modules, "toppra", None)
    with pytest.raises(MissingDependencyError, match=r"pip install 'dpl-aug-env\[retime\]'"):
        time_optimal_timing(np.linspace(0.0, 1.0, 5)[:, None], 0.1, 1.0, 1.0)


def test_a_dataset_is_retimed_episode_by_episode_from_its_actions(tmp_path, monkeypatch):
    small = {"image_size": 32, "garment_resolution": 7}
    collect("expert", "dpl_aug_env/retime-v0", root=tmp_path, episodes=2, env_kwargs=small,
            keep="all", max_steps=30, progress=False)  # fmt: skip
    result = dataset_time_optimal("dpl_aug_env/retime-v0", tmp_path)
    assert result["episodes"] == 2 and result["period_s"] == pytest.approx(0.1)
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    limits = arm_limits()
    episodes = list(minari.load_dataset("dpl_aug_env/retime-v0").iterate_episodes())
    for row, episode in zip(result["per_episode"], episodes, strict=True):
        alone = time_optimal_timing(np.asarray(episode.actions)[:, :8], 0.1,
                                    limits.velocity_max, limits.acceleration_max)  # fmt: skip
        assert row["time_optimal_s"] == alone.duration
        assert row["duration_s"] == pytest.approx(0.1 * (len(episode.actions) - 1))
        assert 0 < row["time_optimal_s"] < row["duration_s"]
    speedups = sorted(row["speedup"] for row in result["per_episode"])
    assert result["speedup_quantiles"]["min"] == speedups[0]
    assert result["speedup_quantiles"]["max"] == speedups[-1]
    out = tmp_path / "retime.json"
    status = main(["time-optimal", "--data", "dpl_aug_env/retime-v0", "--root", str(tmp_path),
                   "--max-episodes", "1", "--json", str(out)])  # fmt: skip
    assert status == 0
    written = json.loads(out.read_text())
    assert written["episodes"] == 1
    assert written["per_episode"][0] == pytest.approx(result["per_episode"][0])
    with pytest.raises(DatasetError, match="no dataset 'dpl_aug_env/absent-v0' in"):
        dataset_time_optimal("dpl_aug_env/absent-v0", tmp_path)
    with pytest.raises(ValueError, match="max_episodes"):
        dataset_time_optimal("dpl_aug_env/retime-v0", tmp_path, max_episodes=0)
