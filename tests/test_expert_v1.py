"""The v1 demonstrator: collision-free lines, its pace, its checks, and v1's grasp-only noslip."""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import dpl_aug_env  # noqa: F401  (registers the envs)
from dpl_aug_env._registration import V0_ENV_ID, V1_ENV_ID
from dpl_aug_env.envs.expert import ScriptedDemonstrator, _pitch
from dpl_aug_env.envs.expert_v1 import DemonstratorPace, ExpertV1Params, ScriptedDemonstratorV1
from dpl_aug_env.envs.garment_pick_place import HOME_POSTURE
from dpl_aug_env.envs.path_ik import CollisionFreeIK, PoseTarget, _turn_axis
from dpl_aug_env.policies.factory import make_demonstrator
from dpl_aug_env.robot import arm_limits


@pytest.fixture(scope="module")
def v1_env():
    env = gym.make(V1_ENV_ID, obs_mode="state")
    yield env
    env.close()


def _distance_in_simulation(env, arm_q: np.ndarray, opening: float) -> float:
    """Smallest arm-to-washer distance, measured on the simulation's own model [m]."""
    base = env.unwrapped
    data = mujoco.MjData(base.model)
    mujoco.mj_copyData(data, base.model, base.data)
    data.qpos[base._arm_qpos] = arm_q
    data.qpos[base._finger_qpos] = 0.5 * opening
    mujoco.mj_kinematics(base.model, data)
    arm = base._subtree_geoms("r_shoulder_pitch_link")
    washer = base._subtree_geoms("washing_machine")
    model = base.model
    arm = [g for g in arm if model.geom_contype[g] or model.geom_conaffinity[g]]
    return min(
        mujoco.mj_geomDistance(model, data, int(a), int(w), 0.3, None) for a in arm for w in washer
    )


def test_a_line_into_the_drum_keeps_its_clearance_and_reaches_its_target(v1_env):
    v1_env.reset(seed=3)
    ik = CollisionFreeIK(clearance=0.012)
    ik.sync(v1_env.unwrapped.model)
    q = HOME_POSTURE.copy()
    targets = [
        PoseTarget((0.33, -0.24, 0.79), rotation=_pitch(-0.8)),
        PoseTarget((0.47, -0.22, 0.72), rotation=_pitch(-0.7)),
        PoseTarget((0.55, -0.22, 0.62), rotation=_pitch(-0.5)),
    ]
    for target in targets:
        path, error = ik.line(q, target, q, 0.09)
        q = path[-1]
    assert error < 0.002
    assert np.all(path >= ik.lower - 1e-9) and np.all(path <= ik.upper + 1e-9)
    # Every point of the last two lines, checked on the simulation's model (drum turned).
    ik2 = CollisionFreeIK(clearance=0.012)
    ik2.sync(v1_env.unwrapped.model)
    q = ik2.line(HOME_POSTURE, targets[0], HOME_POSTURE, 0.09)[0][-1]
    for target in targets[1:]:
        path, _ = ik2.line(q, target, q, 0.09)
        for row in path[1:]:
            assert _distance_in_simulation(v1_env, row, 0.09) > 0.012 - 0.002
        q = path[-1]


def test_a_tilting_hand_reaches_a_basket_the_upright_hand_misses(v1_env):
    """A low orientation weight trades the hand's angle for reach (the far basket corner)."""
    v1_env.reset(seed=3)
    ik = CollisionFreeIK()
    ik.sync(v1_env.unwrapped.model)
    q = ik.line(HOME_POSTURE, PoseTarget((0.33, -0.24, 0.79), rotation=_pitch(-0.8)),
                HOME_POSTURE, 0.0)[0][-1]  # fmt: skip
    far = (-0.15, -0.62, 0.62)
    _, upright = ik.line(q, PoseTarget(far, axis=(0.0, 0.0, 1.0)), q, 0.0)
    path, tilted = ik.line(q, PoseTarget(far, axis=(0.0, 0.0, 1.0), orientation_cost=0.02), q, 0.0)
    assert upright > 0.02 and tilted < 0.01, (upright, tilted)
    # The weight is the target's own: the next line is back to the default.
    assert np.min(ik.frame_task.cost[3:]) == pytest.approx(0.02)
    ik.line(path[-1], PoseTarget(far, axis=(0.0, 0.0, 1.0)), path[-1], 0.0)
    assert np.min(ik.frame_task.cost[3:]) == pytest.approx(ik.orientation_cost)
    with pytest.raises(ValueError, match="orientation_cost"):
        PoseTarget(far, axis=(0.0, 0.0, 1.0), orientation_cost=-1.0)


def test_collision_free_ik_refuses_bad_settings():
    with pytest.raises(ValueError, match="clearance"):
        CollisionFreeIK(clearance=float("nan"))
    with pytest.raises(ValueError, match="detection_distance"):
        CollisionFreeIK(clearance=0.02, detection_distance=0.01)
    with pytest.raises(ValueError, match="step_length"):
        CollisionFreeIK(step_length=0.0)
    with pytest.raises(ValueError, match="iterations"):
        CollisionFreeIK(iterations=0)


def test_pose_targets_and_axis_turns():
    with pytest.raises(ValueError, match="exactly one"):
        PoseTarget((0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="exactly one"):
        PoseTarget((0.0, 0.0, 0.0), rotation=np.eye(3), axis=(0.0, 0.0, 1.0))
    start = _pitch(-0.9)
    turned = _turn_axis(start, np.array([0.0, 0.0, 2.0]))
    np.testing.assert_allclose(turned[:, 2], [0.0, 0.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(turned.T @ turned, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(turned), 1.0, atol=1e-12)


def test_the_demonstrator_refuses_bad_arguments(v1_env):
    with pytest.raises(ValueError, match="style"):
        ScriptedDemonstratorV1(v1_env, style="robotic")
    with pytest.raises(ValueError, match="speed"):
        ScriptedDemonstratorV1(v1_env, speed=float("nan"))
    with pytest.raises(ValueError, match="max_attempts"):
        ScriptedDemonstratorV1(v1_env, max_attempts=0)
    with pytest.raises(ValueError, match="GarmentPickPlaceEnv"):
        ScriptedDemonstratorV1(gym.make("CartPole-v1"))
    with pytest.raises(ValueError, match="joint_speed_fraction"):
        DemonstratorPace(joint_speed_fraction=1.5)
    with pytest.raises(ValueError, match="hand_speed"):
        DemonstratorPace(hand_speed=0.0)
    demonstrator = ScriptedDemonstratorV1(v1_env)
    with pytest.raises(RuntimeError, match="reset"):
        demonstrator.act()


def test_each_env_gets_its_own_demonstrator(v1_env):
    assert isinstance(make_demonstrator(v1_env, "clean", 0), ScriptedDemonstratorV1)
    v0 = gym.make(V0_ENV_ID, obs_mode="state")
    assert type(make_demonstrator(v0, "clean", 0)) is ScriptedDemonstrator
    v0.close()


def test_the_plan_is_reproducible_and_paced_below_a_third_of_the_limits(v1_env):
    plans = []
    for _ in range(2):
        v1_env.reset(seed=5)
        demonstrator = ScriptedDemonstratorV1(v1_env, style="human", seed=5)
        demonstrator.reset(seed=5)
        plans.append(demonstrator.plan)
    np.testing.assert_array_equal(plans[0], plans[1])
    v1_env.reset(seed=5)
    clean = ScriptedDemonstratorV1(v1_env, style="clean", seed=5)
    clean.reset(seed=5)
    speed = np.abs(np.diff(clean.plan[:, :8], axis=0)) / v1_env.unwrapped.config.policy_period
    assert np.all(speed <= clean.pace.joint_speed_fraction * arm_limits().velocity_max + 1e-9)
    assert clean.pace.joint_speed_fraction < 1 / 3
    assert max(clean.ik_errors) < 0.07


def test_v0_runs_noslip_on_every_tick_and_v1_not_at_rest(v1_env):
    v1_env.reset(seed=2)
    assert v1_env.unwrapped.model.opt.noslip_iterations == 0
    v0 = gym.make(V0_ENV_ID, obs_mode="state")
    v0.reset(seed=0)
    v0.step(v0.unwrapped.validate_action(np.append(HOME_POSTURE, 0.09)))
    assert v0.unwrapped.model.opt.noslip_iterations == 3
    v0.close()


def test_a_failed_grasp_is_tried_again_then_given_up(v1_env, monkeypatch):
    base = v1_env.unwrapped
    obs, _ = v1_env.reset(seed=1)
    demonstrator = ScriptedDemonstratorV1(v1_env, style="clean", seed=1, max_attempts=2)
    demonstrator.reset(seed=1)
    monkeypatch.setattr(base, "garment_contacts", lambda: (False, False))
    first_check = min(demonstrator._checks)
    for _ in range(first_check):
        last = demonstrator.act(obs)
    after = demonstrator.act(obs)  # the check runs here and re-plans
    assert demonstrator.attempts == 2
    assert [name for _, name in demonstrator.events] == ["grasp failed"]
    # The retry starts where the first plan stopped: no jump of the arm.
    np.testing.assert_allclose(after[:8], last[:8], atol=1e-6)
    for _ in range(min(demonstrator._checks)):
        demonstrator.act(obs)
    assert [name for _, name in demonstrator.events] == ["grasp failed", "grasp failed",
                                                         "give up"]  # fmt: skip
    np.testing.assert_allclose(demonstrator.plan[-1, :8], HOME_POSTURE)


def test_a_garment_caught_on_a_finger_is_shaken_off_at_most_twice(v1_env, monkeypatch):
    from dpl_aug_env.envs import expert_v1

    base = v1_env.unwrapped
    obs, _ = v1_env.reset(seed=1)
    demonstrator = ScriptedDemonstratorV1(v1_env, style="clean", seed=1)
    demonstrator.reset(seed=1)
    assert sorted(demonstrator._checks.values()) == ["carry", "grasp", "release"]
    release_at = next(i for i, name in demonstrator._checks.items() if name == "release")
    planned = demonstrator.plan
    # Held through the grasp and carry checks, still touching a pad after the release.
    monkeypatch.setattr(type(base), "gripper_opening", property(lambda self: 0.01))
    monkeypatch.setattr(base, "garment_contacts", lambda: (True, True))
    for _ in range(release_at):
        last = demonstrator.act(obs)
    np.testing.assert_array_equal(last, planned[release_at - 1].astype(np.float32))
    monkeypatch.setattr(base, "garment_contacts", lambda: (False, True))
    after = demonstrator.act(obs)
    assert [name for _, name in demonstrator.events] == ["release failed"]
    np.testing.assert_allclose(after[:8], last[:8], atol=0.05)  # no jump of the arm
    assert after[8] == pytest.approx(expert_v1.GRIPPER_RELEASE)
    while not demonstrator.done:
        demonstrator.act(obs)
    assert demonstrator.unhooks == expert_v1.MAX_UNHOOKS
    assert [name for _, name in demonstrator.events] == ["release failed"] * expert_v1.MAX_UNHOOKS
    # A release with both pads free changes nothing.
    demonstrator.reset(seed=1)
    planned = demonstrator.plan
    monkeypatch.setattr(base, "garment_contacts", lambda: (True, True))
    rows = [demonstrator.act(obs) for _ in range(release_at)]
    monkeypatch.setattr(base, "garment_contacts", lambda: (False, False))
    rows += [demonstrator.act(obs) for _ in range(len(planned) - release_at)]
    np.testing.assert_array_equal(np.array(rows), planned.astype(np.float32))
    assert demonstrator.events == []


def test_the_grasp_parameters_are_refused_out_of_range(v1_env):
    for field, bad in [("pinch_depth", -0.01), ("lowest_pinch", 0.05), ("grasp_pitch", 1.5),
                       ("grasp_roll", 2.0), ("squeeze_depth", 0.03), ("lift_height", 0.01),
                       ("carry_roll", float("nan")), ("lift_height", "14 cm"),
                       ("pinch_depth", True)]:  # fmt: skip
        with pytest.raises(ValueError, match=rf"{field} must be a number in \["):
            ExpertV1Params(**{field: bad})
    with pytest.raises(ValueError, match="lift_check must be True or False"):
        ExpertV1Params(lift_check=1)
    with pytest.raises(ValueError, match="params must be an ExpertV1Params, got dict"):
        ScriptedDemonstratorV1(v1_env, params={"grasp_pitch": 0.0})


def test_the_default_parameters_plan_what_no_parameters_plan(v1_env):
    v1_env.reset(seed=2)
    plans = []
    for params in (None, ExpertV1Params()):
        demonstrator = ScriptedDemonstratorV1(v1_env, seed=2, params=params)
        demonstrator.reset(seed=2)
        plans.append(demonstrator.plan)
    np.testing.assert_array_equal(*plans)
    # Other parameters plan another grasp from the same state and draws.
    pitched = ScriptedDemonstratorV1(v1_env, seed=2, params=ExpertV1Params(grasp_pitch=0.0))
    pitched.reset(seed=2)
    assert not np.array_equal(pitched.plan[: len(plans[0])], plans[0][: len(pitched.plan)])
    np.testing.assert_array_equal(ExpertV1Params(grasp_pitch=0.3).grasp_rotation, _pitch(-0.3))


def test_the_pinch_point_follows_the_parameters(v1_env):
    from dpl_aug_env.envs import scene

    floor = float(scene.drum_floor_height(scene.DRUM_AXIS_Y))
    fold = np.array([[0.5, scene.DRUM_AXIS_Y, floor + 0.045], [0.5, scene.DRUM_AXIS_Y + 0.02,
                                                               floor + 0.0065]])  # fmt: skip
    deep = ScriptedDemonstratorV1(v1_env, params=ExpertV1Params(pinch_depth=0.03))
    assert deep.pinch_point(fold)[2] == pytest.approx(floor + 0.015)
    flat = fold.copy()
    flat[0, 2] = floor + 0.0065
    light = ScriptedDemonstratorV1(v1_env, params=ExpertV1Params(lowest_pinch=0.01))
    assert light.pinch_point(flat)[2] == pytest.approx(floor + 0.01)


class _LetGoOnce(ScriptedDemonstratorV1):
    """Finds the first lift does not hold; the ones after it do."""

    asked = 0

    def lift_holds(self) -> bool:
        self.asked += 1
        return self.asked > 1


def test_a_lift_that_does_not_hold_is_put_down_and_grasped_again(v1_env, monkeypatch):
    base = v1_env.unwrapped
    obs, _ = v1_env.reset(seed=1)
    plain = ScriptedDemonstratorV1(v1_env, style="clean", seed=1)
    plain.reset(seed=1)
    assert "hold" not in plain._checks.values()
    params = ExpertV1Params(lift_check=True)
    demonstrator = _LetGoOnce(v1_env, style="clean", seed=1, params=params)
    demonstrator.reset(seed=1)
    np.testing.assert_array_equal(demonstrator.plan, plain.plan)  # a check, not a move
    checks = sorted(demonstrator._checks.items())
    assert [name for _, name in checks] == ["grasp", "hold", "carry", "release"]
    hold_at = checks[1][0]
    monkeypatch.setattr(type(base), "gripper_opening", property(lambda self: 0.01))
    monkeypatch.setattr(base, "garment_contacts", lambda: (True, True))
    for _ in range(hold_at):
        last = demonstrator.act(obs)
    after = demonstrator.act(obs)
    assert [name for _, name in demonstrator.events] == ["hold failed"]
    np.testing.assert_allclose(after[:8], last[:8], atol=0.01)  # one step down, no jump
    # It lays the cloth down closed, opens, backs off, and only then picks the next pinch.
    put_down = demonstrator.plan
    assert list(demonstrator._checks.values()) == ["settled"]
    settled_at = next(iter(demonstrator._checks))
    assert put_down[0, 8] == pytest.approx(0.0) and put_down[settled_at - 1, 8] > 0.05
    assert demonstrator.attempts == 1
    for _ in range(settled_at - 1):
        last = demonstrator.act(obs)
    after = demonstrator.act(obs)
    assert demonstrator.attempts == 2
    assert [name for _, name in demonstrator.events] == ["hold failed"]
    assert "grasp" in demonstrator._checks.values()
    np.testing.assert_allclose(after[:8], last[:8], atol=0.01)  # one step of a move, no jump
    assert after[8] > 0.05  # still open on the way to the new pinch point
    # The default question: both pads on cloth with the fingers apart.
    checked = ScriptedDemonstratorV1(v1_env, style="clean", seed=1, params=params)
    assert checked.lift_holds()
    monkeypatch.setattr(base, "garment_contacts", lambda: (True, False))
    assert not checked.lift_holds()


def test_hold_heights_are_measured_from_each_pads_tip_along_the_finger():
    env = gym.make(V1_ENV_ID, obs_mode="state")
    base = env.unwrapped
    env.reset(seed=1)
    demonstrator = ScriptedDemonstratorV1(env, style="clean", seed=1)
    demonstrator.reset(seed=1)
    grasp_at = next(i for i, name in demonstrator._checks.items() if name == "grasp")
    assert base.garment_hold_heights()[0].size == 0  # open hand, away from the cloth
    for _ in range(grasp_at):
        env.step(demonstrator.act())
    assert all(base.garment_contacts())
    heights = base.garment_hold_heights()
    data, model = base.data, base.model
    n = data.ncon
    for pad, measured in zip(base.finger_pad_geoms, heights, strict=True):
        on_pad = (data.contact.geom[:n] == pad).any(axis=1) & (
            data.contact.flex[:n] == base._garment_flex
        ).any(axis=1)
        along = data.geom_xmat[pad].reshape(3, 3)[:, 2]
        tip = data.geom_xpos[pad] - model.geom_size[pad, 2] * along
        expected = (data.contact.pos[:n][on_pad] - tip) @ along
        assert measured.size == on_pad.sum() > 0
        np.testing.assert_allclose(measured, expected, atol=1e-12)
        assert np.all((measured > -0.01) & (measured < 2 * model.geom_size[pad, 2]))
    env.close()


def test_the_pinch_point_is_below_the_highest_reachable_fold_and_avoids_tried_points():
    from dpl_aug_env.envs import scene
    from dpl_aug_env.envs.expert_v1 import (
        PINCH_DEPTH,
        REACHABLE_X,
        TRIED_RADIUS,
        choose_pinch_point,
    )

    axis_y = scene.DRUM_AXIS_Y
    floor = float(scene.drum_floor_height(axis_y))
    xs = np.linspace(REACHABLE_X[0] + 0.01, REACHABLE_X[1] - 0.01, 9)
    grid = np.array([(x, axis_y + dy, floor + 0.0065) for x in xs for dy in (-0.02, 0.0, 0.02)])
    top, second = 12, 21  # two folds, 45 and 35 mm high, 5 cm apart
    grid[top, 2], grid[second, 2] = floor + 0.045, floor + 0.035
    point = choose_pinch_point(grid)
    np.testing.assert_allclose(point, grid[top] - (0.0, 0.0, PINCH_DEPTH))
    # The top fold slipped once: the next grasp goes to the other one.
    again = choose_pinch_point(grid, [point])
    np.testing.assert_allclose(again, grid[second] - (0.0, 0.0, PINCH_DEPTH))
    assert np.linalg.norm(again[:2] - point[:2]) >= TRIED_RADIUS
    # A flat layer is pinched no lower than 6 mm above the floor; a point past the reachable
    # patch is brought into it.
    flat = grid.copy()
    flat[:, 2] = floor + 0.0065
    flat[:, 0] += 0.2
    low = choose_pinch_point(flat)
    assert low[2] == pytest.approx(floor + 0.006) and low[0] == pytest.approx(REACHABLE_X[1])
