"""The Table I protocol on short real rollouts, and the table1 command's arguments."""

import hashlib
import math

import numpy as np
import pytest
from spies import PixelSpy

from dpl_aug_env.cli import main
from dpl_aug_env.envs.garment_pick_place import HOME_POSTURE
from dpl_aug_env.table1 import (
    Condition,
    format_table1,
    reductions,
    run_condition,
    select_conditions,
)


class SwingPlan:
    """A short plan of 10 Hz waypoints: a swing of the shoulder and elbow and back.

    Small enough that at 2x no velocity or acceleration limit binds (the MPC's bounded, QP
    ticks would otherwise switch its acceleration from bound to bound).
    """

    def __init__(self, env, seed):
        t = np.linspace(0.0, 1.0, 16)
        plan = np.tile(np.append(HOME_POSTURE, 0.09), (16, 1))
        plan[:, 0] += 0.2 * np.sin(np.pi * t)
        plan[:, 3] -= 0.16 * np.sin(np.pi * t)
        self.plan = plan.astype(np.float32)
        self.index = 0

    def reset(self):
        """Start the plan again."""
        self.index = 0

    @property
    def done(self):
        """Whether the plan has been played."""
        return self.index >= len(self.plan)

    def act(self, obs):
        """Return the next waypoint and move on."""
        row = self.plan[min(self.index, len(self.plan) - 1)]
        self.index += 1
        return row

    def reference(self, obs, horizon, advance=False):
        """Return the next ``horizon`` waypoints."""
        rows = np.minimum(np.arange(self.index, self.index + horizon), len(self.plan) - 1)
        if advance:
            self.index += 1
        return self.plan[rows]


@pytest.fixture(scope="module")
def rows():
    out = []
    for condition in (
        Condition("linear", 2.0),
        Condition("mpc", 2.0),
        Condition("mpc", 2.0, mpc_joints=(0, 1, 2, 3, 4)),
    ):
        result = run_condition(
            condition, [0, 1], SwingPlan, preview=3, keep_log_for=0, max_steps=20
        )
        out.append(result)
    return out


def test_rows_hold_the_documented_fields(rows):
    row = rows[1]["row"]
    for key in (
        "smoother",
        "speed",
        "mpc_joints",
        "mean_abs_vel",
        "mean_abs_acc",
        "mean_abs_jerk",
        "success_rate",
        "mean_task_time_s",
        "tracking_rmse",
    ):
        assert key in row
    assert row["smoother"] == "mpc" and row["speed"] == 2.0 and row["episodes"] == 2
    assert row["success_rate"] == 0.0 and math.isnan(row["mean_task_time_s"])
    assert rows[2]["row"]["mpc_joints"] == [0, 1, 2, 3, 4]
    assert rows[2]["row"]["metric_joints"] == [0, 1, 2, 3, 4]
    assert row["sparc_waypoint_cutoff_hz"] == pytest.approx(40.0)  # 2 x 20 waypoints/s
    assert math.isfinite(row["sparc_waypoint"])
    assert all(math.isfinite(e["sparc_waypoint"]) for e in row["per_episode"])


def test_every_condition_measures_the_same_window(rows):
    for result in rows:
        log = result["trace"]["log"]
        # 16 waypoints at 2x: 16 x 50 ms = 0.8 s = 160 ticks of 5 ms.
        assert log["position"].shape == (160, 8)
        assert result["row"]["per_episode"][0]["window_steps"] == 16
        np.testing.assert_allclose(log["time"][-1] - log["time"][0], 159 * 0.005)


def test_mpc_is_smoother_than_linear_on_a_swing(rows):
    table = reductions([r["row"] for r in rows], 2.0)
    assert set(table) == {"mpc 2x", "mpc[0-4] 2x"}
    assert table["mpc 2x"]["jerk"] < -0.3
    assert table["mpc 2x"]["acc"] < 0.0
    # The commanded motion too: the MPC's setpoints have no velocity kinks at the waypoints.
    assert table["mpc 2x"]["setpoints"]["jerk"] < -0.3
    jerks = [
        np.mean([np.mean(e["setpoint_per_joint"]["mean_abs_jerk"]) for e in row["per_episode"]])
        for row in (rows[0]["row"], rows[1]["row"])
    ]
    assert table["mpc 2x"]["setpoints"]["jerk"] == pytest.approx(jerks[1] / jerks[0] - 1)
    linear_setpoints = rows[0]["row"]["setpoints"]
    assert linear_setpoints["mean_abs_jerk"] > rows[1]["row"]["setpoints"]["mean_abs_jerk"] > 0
    assert rows[1]["row"]["per_episode"][0]["qp_fraction"] == 0.0
    text = format_table1({"conditions": [r["row"] for r in rows], "reductions": {"2x": table}})
    assert "| mpc[0-4] 2x | 0-4 |" in text
    assert "mpc 2x vs linear 2x" in text and "; setpoints |a| " in text


def test_success_is_compared_seed_by_seed_against_linear(rows):
    linear, mpc = rows[0]["row"], rows[1]["row"]
    flip = [True, False]  # made-up outcomes: the MPC row wins seed 0, linear wins seed 1
    pairs = zip(mpc["per_episode"], linear["per_episode"], flip, strict=True)
    won_episodes, lost_episodes = zip(*[({**m, "success": f}, {**li, "success": not f})
                                        for m, li, f in pairs], strict=True)  # fmt: skip
    won = {**mpc, "per_episode": list(won_episodes)}
    lost = {**linear, "per_episode": list(lost_episodes)}
    test = reductions([lost, won], 2.0)["mpc 2x"]["success_test"]
    assert (test["both"], test["first_only"], test["second_only"], test["neither"]) == (0, 1, 1, 0)
    assert test["p_value"] == 1.0
    shifted = {**won, "per_episode": won["per_episode"][::-1]}  # other seed order: not paired
    assert "success_test" not in reductions([lost, shifted], 2.0)["mpc 2x"]
    table = {"2x": reductions([lost, won], 2.0)}
    text = format_table1({"conditions": [lost, won], "reductions": table})
    assert "(1 seeds won, 1 lost, McNemar p = 1)" in text


def test_reference_is_the_waypoints_linear_interpolation(rows):
    trace = rows[0]["trace"]
    # Linear interpolation tracks its own reference exactly in the setpoints.
    np.testing.assert_allclose(
        trace["log"]["setpoint_position"][:, [0, 3]], trace["reference"][:, [0, 3]], atol=1e-9
    )


def test_table1_rejects_bad_arguments(capsys):
    with pytest.raises(SystemExit, match=r"^2$"):
        main(["table1", "--smoothers", "spline", "--episodes", "1"])
    assert "invalid choice: 'spline'" in capsys.readouterr().err
    with pytest.raises(ValueError, match="unknown smoothers"):
        select_conditions([2.0], ["spline"])
    with pytest.raises(SystemExit, match=r"^2$"):
        main(["table1", "--speeds", "0"])
    assert "--speeds: must be a speed in [0.25, 8], got 0" in capsys.readouterr().err


def test_run_table1_reuses_finished_conditions_and_checks_settings(rows, tmp_path):
    from dpl_aug_env.rollout import task_fingerprint
    from dpl_aug_env.table1 import load_traces, run_table1, save_traces

    linear = rows[0]
    settings = {
        "env_id": "dpl_aug_env/GarmentPickPlace-v0",
        "policy": "expert",
        "checkpoint": None,
        "episodes": 2,
        "seeds": [0, 1],
        "preview": 3,
        "env_kwargs": {},
        "task_fingerprint": task_fingerprint("dpl_aug_env/GarmentPickPlace-v0", 0),
    }
    path = save_traces(tmp_path / "t.traces.npz", {"linear 2x": linear["trace"]})
    traces = load_traces(path)
    np.testing.assert_array_equal(traces["linear 2x"]["reference"], linear["trace"]["reference"])
    previous = {"settings": settings, "conditions": [linear["row"]]}

    def resume(earlier, preview=3):
        return run_table1(
            "expert",
            episodes=2,
            conditions=[Condition("linear", 2.0)],
            preview=preview,
            progress=False,
            previous=earlier,
            previous_traces=traces,
            env_id="dpl_aug_env/GarmentPickPlace-v0",
        )

    result, _ = resume(previous)
    assert result["conditions"] == [linear["row"]]  # reused: no episode was run
    assert result["settings"] == settings
    assert result["checkpoint"] is None  # the demonstrator has none
    with pytest.raises(ValueError, match="other settings"):
        resume(previous, preview=5)
    # Episodes of a task that has changed since (another fingerprint) are not reused.
    stale = {"settings": {**settings, "task_fingerprint": "0" * 16}, "conditions": [linear["row"]]}
    with pytest.raises(ValueError, match="other settings"):
        resume(stale)
    # A row made with other smoother options is not reused under the same label.
    other = {"settings": settings, "conditions": [{**linear["row"], "options": {"q": 1.0}}]}
    with pytest.raises(ValueError, match="smoother options"):
        resume(other)


def test_mpc_options_reach_the_mpc_conditions_only_and_unknown_ones_are_refused(capsys):
    from dpl_aug_env.cli import main
    from dpl_aug_env.table1 import with_mpc_options

    conditions = with_mpc_options(select_conditions([2.0], ["mpc", "mpc5"]),
                                  {"terminal_braking": True})  # fmt: skip
    assert [c.options for c in conditions] == [
        {},
        {"terminal_braking": True},
        {"terminal_braking": True},
    ]
    assert conditions[2].smoother_options()["mpc_joints"] == [0, 1, 2, 3, 4]
    with pytest.raises(ValueError, match="bogus"):
        with_mpc_options(conditions, {"bogus": 1})
    assert main(["table1", "--smoother-option", "bogus=1", "--episodes", "1"]) == 2
    err = capsys.readouterr().err
    assert "bogus" in err and len(err.strip().splitlines()) == 1


def test_the_task_fingerprint_follows_the_task():
    from dpl_aug_env.envs.garment_pick_place_v1 import TaskVariation
    from dpl_aug_env.rollout import task_fingerprint

    v1 = "dpl_aug_env/GarmentPickPlace-v1"
    first = task_fingerprint(v1, 0)
    assert task_fingerprint(v1, 0) == first and len(first) == 16
    assert task_fingerprint(v1, 1) != first
    moved = TaskVariation(basket_offset_x=(0.0, 0.0), basket_offset_y=(0.0, 0.0))
    assert task_fingerprint(v1, 0, {"variation": moved}) != first


def test_limit_exceedance_counts_ticks_over_the_limits():
    from types import SimpleNamespace

    from dpl_aug_env.table1 import limit_exceedance

    limits = SimpleNamespace(
        velocity_max=np.array([1.0, 1.0]), acceleration_max=np.array([50.0, 50.0])
    )
    dt = 0.01
    t = np.arange(0.0, 1.0, dt)
    slow = np.column_stack([0.5 * t, np.zeros_like(t)])  # 0.5 rad/s, no acceleration
    assert limit_exceedance(slow, dt, limits) == {"velocity": 0.0, "acceleration": 0.0}
    fast = slow.copy()
    fast[50:, 1] = 2.0 * (t[50:] - t[50])  # joint 1 jumps to 2 rad/s halfway
    out = limit_exceedance(fast, dt, limits)
    assert out["velocity"] == pytest.approx(49 / 99)
    assert out["acceleration"] == pytest.approx(1 / 98)  # the one kink: 200 rad/s² > 50


def test_rows_report_setpoints_over_the_limits(rows):
    for result in rows:
        assert result["row"]["setpoints_over_velocity_limit"] == 0.0  # a small swing


def test_select_conditions_keeps_linear_and_names_the_paper_setup():
    from dpl_aug_env.table1 import select_conditions

    labels = [c.label for c in select_conditions([1.0, 2.0], ["mpc5"])]
    assert labels == ["linear 1x", "mpc[0-4] 1x", "linear 2x", "mpc[0-4] 2x"]
    assert len(select_conditions([2.0])) == 6
    with pytest.raises(ValueError, match="choose from linear, mpc, mpc5"):
        select_conditions([2.0], ["spline"])


class WithoutPlanEnd:
    """The demonstrator seen as a learned policy: same waypoints, no ``done``."""

    def __init__(self, policy):
        self._policy = policy

    def reset(self, seed=None):
        """Reset the demonstrator with the episode's seed."""
        self._policy.reset(seed=seed)

    def act(self, obs):
        """Return the demonstrator's next waypoint."""
        return self._policy.act(obs)

    def reference(self, obs, horizon, advance=False):
        """Return the demonstrator's next ``horizon`` waypoints."""
        return self._policy.reference(obs, horizon, advance=advance)


@pytest.mark.slow
def test_a_policy_without_plan_end_is_measured_until_success():
    import gymnasium as gym

    from dpl_aug_env._registration import DEFAULT_ENV_ID as ENV_ID
    from dpl_aug_env.policies.factory import make_policy
    from dpl_aug_env.table1 import run_episode_motion
    from dpl_aug_env.wrappers import SpeedSmoothingWrapper

    env = gym.make(ENV_ID, obs_mode="state")
    try:
        wrapper = SpeedSmoothingWrapper(env, speed=2.0, smoother="linear", preview=1)
        policy = WithoutPlanEnd(make_policy("expert", env, seed=0))
        outcome = run_episode_motion(wrapper, policy, seed=0)
    finally:
        env.close()
    assert outcome["success"]
    # The window is the task: it ends with the step that succeeds, and nothing runs after it.
    assert outcome["window_steps"] == outcome["steps"]
    ticks = len(outcome["log"]["time"])
    assert ticks == outcome["window_steps"] * 10
    np.testing.assert_allclose(outcome["log"]["time"][-1], outcome["task_time_s"], atol=1e-9)


def test_rows_compare_measured_and_commanded_motion(rows):
    from dpl_aug_env.robot import arm_limits

    dt = 0.005
    for result in rows:
        log = result["trace"]["log"]
        episode = result["row"]["per_episode"][0]

        def velocity(x):
            return np.gradient(x, dt, axis=0, edge_order=2)

        peak = np.abs(velocity(log["position"])).max(axis=0) / arm_limits().velocity_max
        assert episode["peak_speed_over_limit"] == pytest.approx(peak.max(), rel=1e-9)
        assert episode["peak_speed_over_limit"] < 1.0  # a small swing
        measured_acc = np.abs(velocity(velocity(log["position"]))).mean()
        commanded_acc = np.abs(velocity(velocity(log["setpoint_position"]))).mean()
        assert episode["measured_over_setpoint_acc"] == pytest.approx(
            measured_acc / commanded_acc, rel=1e-6
        )
        assert result["row"]["peak_speed_over_limit"] == max(
            e["peak_speed_over_limit"] for e in result["row"]["per_episode"]
        )


@pytest.mark.slow
def test_a_table_can_show_its_policy_a_frozen_camera():
    import gymnasium as gym

    from dpl_aug_env.table1 import run_episode_motion, run_table1
    from dpl_aug_env.wrappers import SpeedSmoothingWrapper

    env = gym.make("dpl_aug_env/GarmentPickPlace-v1", obs_mode="pixels", image_size=32,
                   garment_resolution=7)  # fmt: skip
    wrapper = SpeedSmoothingWrapper(env, speed=2.0, smoother="mpc", preview=3)
    spy = PixelSpy(env, 0)
    try:
        run_episode_motion(wrapper, spy, 0, max_steps=8)
        live = spy.frames
        run_episode_motion(wrapper, spy, 0, max_steps=8, pixels="frozen")
        frozen = spy.frames
    finally:
        wrapper.close()
    np.testing.assert_array_equal(frozen[0], live[0])
    assert all(np.array_equal(frozen[0], f) for f in frozen)
    assert not all(np.array_equal(live[0], f) for f in live)  # the arm moves in view
    with pytest.raises(ValueError, match="pixels must be one of live, frozen, shuffled"):
        run_table1("sarnn", episodes=1, pixels="blind", progress=False)
    with pytest.raises(ValueError, match="needs a pixel policy"):
        run_table1("expert", episodes=1, pixels="frozen", progress=False)


@pytest.mark.slow
def test_a_table_names_the_packaged_checkpoint_it_ran():
    from dpl_aug_env.policies.checkpoint import default_checkpoint_path
    from dpl_aug_env.table1 import Condition, run_table1

    result, _ = run_table1(
        "sarnn",
        episodes=1,
        conditions=[Condition("linear", 2.0)],
        progress=False,
        max_steps=2,
        env_kwargs={"garment_resolution": 7},
        env_id="dpl_aug_env/GarmentPickPlace-v1",
    )
    assert result["settings"]["checkpoint"] is None  # as given: resuming compares this
    packaged = default_checkpoint_path("dpl_aug_env/GarmentPickPlace-v1")
    assert result["checkpoint"] == f"dpl_aug_env/policies/checkpoints/{packaged.name}"
    assert result["checkpoint_sha256"] == hashlib.sha256(packaged.read_bytes()).hexdigest()


def test_the_speed_figure_needs_three_speeds_and_draws_each_smoother(tmp_path):
    from dpl_aug_env.table1 import write_speed_figure

    def row(smoother, speed, rate):
        return {"smoother": smoother, "speed": speed, "success_rate": rate, "mpc_joints": None,
                "options": {}, "success_ci95": [rate / 2, (1 + rate) / 2],
                "mean_abs_jerk": 10.0 * speed}  # fmt: skip

    rows = [row(s, v, 0.5) for s in ("linear", "mpc") for v in (1.0, 2.0)]
    result = {"policy": "sarnn", "seeds": [0, 1], "conditions": rows}
    assert write_speed_figure(result, tmp_path) is None
    result["conditions"] += [row("linear", 3.0, 0.2), row("mpc", 3.0, 0.4)]
    path = write_speed_figure(result, tmp_path)
    assert path == tmp_path / "speeds.png" and path.stat().st_size > 10_000
