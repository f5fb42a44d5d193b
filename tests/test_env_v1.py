"""``GarmentPickPlace-v1``: each source of variation, the camera's view, determinism, v0 kept."""

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from checkers import JOINT_TARGET_ACTIONS, check_env_strictly

from dpl_aug_env.envs.garment_pick_place_v1 import (
    GarmentPickPlaceV1Env,
    HeadCamera,
    TaskVariation,
    look_at_quaternion,
)

V1 = "dpl_aug_env/GarmentPickPlace-v1"


@pytest.fixture(scope="module")
def v1():
    env = gym.make(V1, obs_mode="pixels")
    yield env
    env.close()


def _tasks(env, seeds):
    return [env.reset(seed=seed)[1]["task"] for seed in seeds]


def test_every_source_of_variation_is_drawn_and_recorded(v1):
    tasks = _tasks(v1, range(6))
    v = TaskVariation()
    for key, bounds in (
        ("garment_size_m", v.garment_size),
        ("garment_mass_kg", v.garment_mass),
        ("garment_stiffness_s", v.garment_stiffness),
        ("garment_crumple_m", v.crumple),
        ("drum_angle_rad", v.drum_angle),
        ("light_scale", v.light_scale),
        ("garment_yaw_rad", (-np.pi, np.pi)),
    ):
        values = [t[key] for t in tasks]
        assert all(bounds[0] <= x <= bounds[1] for x in values), key
        assert len(set(values)) == len(values), f"{key} does not vary"
    offsets = np.array([t["basket_offset_m"] for t in tasks])
    for axis, bounds in enumerate((v.basket_offset_x, v.basket_offset_y)):
        assert np.all((offsets[:, axis] >= bounds[0]) & (offsets[:, axis] <= bounds[1]))
    assert np.ptp(offsets, axis=0).min() > 0.02
    assert len({tuple(t["garment_colour"]) for t in tasks}) >= 3
    assert {t["garment_folded"] for t in tasks} == {True, False}


def test_the_variation_is_applied_to_the_simulation(v1):
    base = v1.unwrapped
    m = base.model
    _, info = v1.reset(seed=3)
    task = info["task"]
    vertices = base.garment_vertices()
    bodies = base._garment_bodies
    # Size: the constraints' rest lengths follow the drawn side (a 9 x 9 grid has 8 spacings).
    flex = base._garment_flex
    first = m.flex_edgeadr[flex]
    edge = m.flexedge_length0[first]
    assert edge == pytest.approx(task["garment_size_m"] / 8, rel=1e-6) or edge == pytest.approx(
        task["garment_size_m"] / 8 * np.sqrt(2), rel=1e-6
    )
    assert m.body_mass[bodies].sum() == pytest.approx(task["garment_mass_kg"], rel=1e-9)
    np.testing.assert_allclose(m.flex_rgba[flex, :3], task["garment_colour"])
    basket = m.body(base._basket_body).pos
    np.testing.assert_allclose(basket[:2], base._basket_pos0[:2] + task["basket_offset_m"])
    np.testing.assert_allclose(base.basket_centre[:2] - task["basket_offset_m"], (0.13, -0.62))
    # The basket's walls enclose the inner size that success is judged on.
    walls = {n: m.geom(f"basket_wall_{n}") for n in ("front", "back", "left", "right")}
    inner_x = walls["front"].pos[0] - walls["back"].pos[0] - 2 * walls["front"].size[0]
    inner_y = walls["left"].pos[1] - walls["right"].pos[1] - 2 * walls["left"].size[1]
    np.testing.assert_allclose((inner_x, inner_y), TaskVariation().basket_inner_size)
    np.testing.assert_allclose(2 * base.basket_inner_half_size[:2], (inner_x, inner_y))
    # The garment settled on the drum floor, inside the drum.
    assert vertices[:, 0].min() > 0.3 and vertices[:, 2].max() < 0.75


def test_a_seed_gives_the_same_task_and_frame_and_v0_is_unchanged(v1):
    obs_a, info_a = v1.reset(seed=11)
    _, info_b = v1.reset(seed=12)
    obs_c, info_c = v1.reset(seed=11)
    assert info_a["task"] == info_c["task"] != info_b["task"]
    np.testing.assert_array_equal(obs_a["pixels"], obs_c["pixels"])
    v0 = gym.make("dpl_aug_env/GarmentPickPlace-v0", obs_mode="state")
    try:
        _, info = v0.reset(seed=0)
        assert "task" not in info
        np.testing.assert_allclose(v0.unwrapped.basket_centre, (0.13, -0.62, 0.39))
    finally:
        v0.close()


def test_bad_variations_are_refused():
    with pytest.raises(ValueError, match="garment_size"):
        TaskVariation(garment_size=(0.3, 0.2))
    with pytest.raises(ValueError, match="fold_probability"):
        TaskVariation(fold_probability=1.5)
    with pytest.raises(ValueError, match="colours"):
        TaskVariation(colours=((1.0, 2.0, 0.0),))
    with pytest.raises(ValueError, match="variation must be a TaskVariation"):
        GarmentPickPlaceV1Env(variation={"garment_size": (0.2, 0.2)})
    with pytest.raises(ValueError, match="fovy must be in"):
        HeadCamera(fovy=200.0)
    with pytest.raises(ValueError, match="look_at must be 3 finite"):
        HeadCamera(look_at=(0.0, float("nan"), 0.5))
    with pytest.raises(ValueError, match="camera must be a HeadCamera"):
        GarmentPickPlaceV1Env(camera=(0, 0, 0))
    with pytest.raises(ValueError, match="basket_inner_size"):
        TaskVariation(basket_inner_size=(0.3, 0.05))
    with pytest.raises(ValueError, match="basket_reach"):
        TaskVariation(basket_reach=-0.1)
    # A basket range inside the washing machine cannot be drawn.
    env = GarmentPickPlaceV1Env(variation=TaskVariation(basket_offset_x=(0.4, 0.4)))
    try:
        with pytest.raises(ValueError, match="no basket offset"):
            env.reset(seed=0)
    finally:
        env.close()


def test_look_at_points_the_camera_axis_at_the_target():
    eye, target = np.array([0.1, -0.3, 1.4]), np.array([0.4, -0.35, 0.5])
    quat = look_at_quaternion(eye, target)
    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, quat)
    axis = -mat.reshape(3, 3)[:, 2]  # the camera looks along -Z
    np.testing.assert_allclose(axis, (target - eye) / np.linalg.norm(target - eye), atol=1e-12)
    assert mat.reshape(3, 3)[2, 1] > 0  # +Y (image up) points up


@pytest.mark.slow
def test_the_garment_and_the_basket_are_in_the_first_frame_of_100_resets():
    """Visible: garment and basket-floor pixels in a segmentation render of the 64 x 64 view.

    The same resets check the basket's draw: it touches neither the robot nor the washer, it
    lies within reach of the shoulder, and it lands both beside the body and far from it.
    """
    env = gym.make(V1, obs_mode="pixels")
    base = env.unwrapped
    model, data = base.model, base.data
    renderer = mujoco.Renderer(model, 64, 64)
    renderer.enable_segmentation_rendering()
    floor = model.geom("basket_floor").id
    basket = set(base._basket_geoms.tolist())
    neighbours = set(base._basket_neighbours.tolist())
    shoulder = data.xpos[model.body("r_shoulder_pitch_link").id, :2].copy()
    garment, basket_floor, centres = [], [], []
    try:
        for seed in range(100):
            env.reset(seed=seed)
            renderer.update_scene(data, camera="head_camera",
                                  scene_option=base._camera_option)  # fmt: skip
            segmentation = renderer.render()
            garment.append(int((segmentation[..., 1] == mujoco.mjtObj.mjOBJ_FLEX).sum()))
            on_geom = segmentation[..., 1] == mujoco.mjtObj.mjOBJ_GEOM
            basket_floor.append(int((on_geom & (segmentation[..., 0] == floor)).sum()))
            for i in range(data.ncon):
                pair = {int(data.contact[i].geom[0]), int(data.contact[i].geom[1])}
                assert not (pair & basket and pair & neighbours), (seed, pair)
            centres.append(base.basket_centre[:2])
    finally:
        renderer.close()
        env.close()
    assert min(garment) >= 5, garment
    assert min(basket_floor) >= 50, basket_floor
    centres = np.array(centres)
    assert np.linalg.norm(centres - shoulder, axis=1).max() <= TaskVariation().basket_reach
    beside_body = (centres[:, 0] < 0.05) & (centres[:, 1] > -0.52)
    far_out = centres[:, 1] < -0.66
    assert beside_body.sum() >= 5 and far_out.sum() >= 5


@pytest.mark.slow
def test_check_env_is_clean():
    from gymnasium.utils.env_checker import check_env

    env = gym.make(V1, obs_mode="state")
    try:
        check_env_strictly(check_env, env.unwrapped, JOINT_TARGET_ACTIONS, skip_render_check=True)
    finally:
        env.close()


@pytest.mark.slow
def test_a_demonstrated_episode_keeps_the_cloth_out_of_drum_and_fingers_and_off_the_washer():
    """Penetration depth of the cloth's vertex spheres over a whole demonstrated episode.

    Bounds: into a drum panel less than the panel's half thickness (15 mm of 30: a vertex's
    centre never reaches the panel's far half, so it cannot pass through), into a finger pad
    less than a vertex's radius (6.5 mm).
    """
    from dpl_aug_env.policies.factory import make_policy
    from dpl_aug_env.rollout import EpisodeObserver, run_episode

    env = gym.make(V1, obs_mode="state")
    base = env.unwrapped
    model, data = base.model, base.data
    deepest: dict[str, float] = {"drum": 0.0, "pad": 0.0}
    noslip: dict[bool, set[int]] = {True: set(), False: set()}

    class Depth(EpisodeObserver):
        def on_step(self, env, transition):
            noslip[any(base.garment_contacts())].add(int(model.opt.noslip_iterations))
            for i in range(data.ncon):
                contact = data.contact[i]
                if base._garment_flex not in (contact.flex[0], contact.flex[1]):
                    continue
                geom = max(contact.geom[0], contact.geom[1])
                name = model.geom(geom).name if geom >= 0 else ""
                kind = "drum" if name.startswith("drum_panel") else "pad" if "pad" in name else None
                if kind is not None:
                    deepest[kind] = max(deepest[kind], -contact.dist)

    try:
        outcome = run_episode(env, make_policy("expert", env, seed=6), 6, observers=[Depth()])
    finally:
        env.close()
    assert outcome.success
    assert deepest["drum"] < 0.015, deepest
    assert deepest["pad"] < base.config.garment.radius, deepest
    # The v1 demonstrator's path keeps the arm off the washer, and v1 runs noslip only in grasp.
    assert outcome.final_info["arm_washer_contacts"] == 0
    assert 3 in noslip[True] and noslip[False] == {0}, noslip
