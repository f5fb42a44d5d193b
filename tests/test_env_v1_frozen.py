"""``GarmentPickPlace-v1`` is frozen: its reset states and one episode are pinned by a fingerprint.

This test fails on any change to v1: to what a seed draws (the garment's size, mass, stiffness,
colour, fold, crumple and place, the basket's place, the drum's turn, the light), to the
compiled scene (the cloth's vertices after they settle, the basket's pose, the lights, the head
camera), or to the dynamics of ``env.step`` (the first 12 s of a demonstrator's episode, its
actions replayed open loop: joint angles, garment centroid, gripper, reward and info every step).

**The fix for a failure is a new env id** (``GarmentPickPlace-v2``, registered beside v1, with
a line in the env's version history), **not a new fingerprint**: figures published for v1 must
stay reproducible with ``gym.make("dpl_aug_env/GarmentPickPlace-v1")``. Regenerate
``tests/data/v1_fingerprint.json`` (``python tests/test_env_v1_frozen.py``) only when the
fingerprint itself gains a field, and then check that the old fields are unchanged.

Arrays are stored as SHA-256 digests of their values rounded to :data:`DECIMALS` places
(positions to 1 µm), so that a real change flips the digest; a few raw numbers are stored
beside them so that a failure says what moved and by how much. MuJoCo is deterministic on one
machine: two runs give the same bits (a CPU with other floating-point kernels may differ in the
last digits, which the rounding absorbs unless a value sits on a rounding boundary).

The demonstrator's actions are stored, not recomputed, so that a change to the demonstrator
(which is not part of the env) does not fail this test; the episode checks the env's response
to a fixed action stream.
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import dpl_aug_env  # noqa: F401  (registers the envs when run as a script)

V1 = "dpl_aug_env/GarmentPickPlace-v1"
FINGERPRINT_FILE = Path(__file__).parent / "data" / "v1_fingerprint.json"
SEEDS = (0, 1, 7)
"""Seeds whose reset states are pinned."""
EPISODE_SEED = 0
"""Seed of the pinned episode."""
EPISODE_STEPS = 120
"""Policy steps of the pinned episode (12 s; on seed 0 the demonstrator grasps at step 69 and
holds the garment from then on)."""
DECIMALS = 6
"""Decimal places kept before hashing (1 µm for positions)."""


def digest(*arrays: Any, decimals: int = DECIMALS) -> str:
    """Return the SHA-256 hex digest of the arrays' values rounded to ``decimals`` places.

    Shapes are part of the digest; ``-0.0`` is hashed as ``0.0``.
    """
    h = hashlib.sha256()
    for array in arrays:
        values = np.round(np.asarray(array, dtype=np.float64), decimals) + 0.0
        h.update(repr(values.shape).encode())
        h.update(np.ascontiguousarray(values).tobytes())
    return h.hexdigest()


def _make_env() -> gym.Env:
    return gym.make(V1, obs_mode="state")


def _ids(model: mujoco.MjModel, kind: mujoco.mjtObj, prefix: str) -> list[int]:
    count = {mujoco.mjtObj.mjOBJ_GEOM: model.ngeom, mujoco.mjtObj.mjOBJ_BODY: model.nbody}[kind]
    return [i for i in range(count) if (mujoco.mj_id2name(model, kind, i) or "").startswith(prefix)]


def reset_fingerprint(env: gym.Env, seed: int) -> dict[str, Any]:
    """Return the fingerprint of the reset state on ``seed``: digests and a few raw numbers."""
    obs, info = env.reset(seed=seed)
    base = env.unwrapped
    m, d = base.model, base.data
    basket_geoms = _ids(m, mujoco.mjtObj.mjOBJ_GEOM, "basket")
    drum_geoms = _ids(m, mujoco.mjtObj.mjOBJ_GEOM, "drum")
    camera = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, "head_camera")
    basket = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "basket")
    vertices = base.garment_vertices()
    task = info["task"]
    return {
        "digests": {
            "garment_vertices": digest(vertices),
            "garment_build": digest(
                m.body_pos[base._garment_bodies],
                m.body_mass[base._garment_bodies],
                m.eq_solref[m.eq_type == mujoco.mjtEq.mjEQ_FLEX],
                m.eq_data[m.eq_type == mujoco.mjtEq.mjEQ_FLEX],
            ),
            "colours": digest(m.flex_rgba, m.geom_rgba),
            "basket": digest(
                d.xpos[basket],
                d.xquat[basket],
                m.geom_size[basket_geoms],
                d.geom_xpos[basket_geoms],
            ),
            "drum": digest(d.geom_xpos[drum_geoms], d.geom_xmat[drum_geoms]),
            "lights": digest(
                d.light_xpos,
                d.light_xdir,
                m.light_diffuse,
                m.light_ambient,
                m.light_specular,
                m.vis.headlight.diffuse,
                m.vis.headlight.ambient,
            ),
            "camera": digest(
                m.cam_pos[camera],
                m.cam_quat[camera],
                m.cam_fovy[camera],
                d.cam_xpos[camera],
                d.cam_xmat[camera],
            ),
            "robot": digest(d.qpos[: m.nq - 3 * len(base._garment_bodies)], d.ctrl),
            "observation": digest(*(obs[key] for key in sorted(obs))),
        },
        "raw": {
            "garment_centroid_m": vertices.mean(axis=0).round(DECIMALS).tolist(),
            "basket_position_m": d.xpos[basket].round(DECIMALS).tolist(),
            "light_diffuse": m.light_diffuse[0].astype(float).round(DECIMALS).tolist(),
            "camera_position_m": d.cam_xpos[camera].round(DECIMALS).tolist(),
            "garment_colour": [round(v, DECIMALS) for v in task["garment_colour"]],
            "task": {
                key: (round(value, DECIMALS) if isinstance(value, float) else value)
                for key, value in sorted(task.items())
                if not isinstance(value, list)
            },
        },
    }


def episode_fingerprint(env: gym.Env, seed: int, actions: np.ndarray) -> dict[str, Any]:
    """Return the fingerprint of ``actions`` replayed from the reset on ``seed``."""
    env.reset(seed=seed)
    agent, garment, gripper, rewards, infos = [], [], [], [], []
    keys: list[str] | None = None
    for action in actions:
        obs, reward, terminated, truncated, info = env.step(action)
        keys = keys or sorted(k for k, v in info.items() if isinstance(v, int | float | bool))
        agent.append(obs["agent_pos"])
        garment.append(obs["garment_pos"])
        gripper.append(obs["gripper_pos"])
        rewards.append(reward)
        infos.append([float(info[k]) for k in keys])
        if terminated or truncated:
            break
    last = infos[-1]
    return {
        "steps": len(rewards),
        "digests": {
            "agent_pos": digest(np.array(agent)),
            "garment_centroid": digest(np.array(garment)),
            "gripper_pos": digest(np.array(gripper)),
            "reward": digest(np.array(rewards)),
            "info": digest(np.array(infos)),
        },
        "raw": {
            "return": round(float(np.sum(rewards)), DECIMALS),
            "grasped_steps": int(sum(row[keys.index("is_grasped")] for row in infos)),
            "final_agent_pos": np.round(agent[-1].astype(float), DECIMALS).tolist(),
            "final_garment_centroid_m": np.round(garment[-1].astype(float), DECIMALS).tolist(),
            "final_info": {k: round(v, DECIMALS) for k, v in zip(keys, last, strict=True)},
        },
    }


def demonstrator_actions(env: gym.Env, seed: int, steps: int) -> np.ndarray:
    """Return the v1 demonstrator's first ``steps`` actions on ``seed``, closed loop (float32)."""
    from dpl_aug_env.rollout import make_demonstrator, reset_policy

    obs, _ = env.reset(seed=seed)
    expert = make_demonstrator(env, "clean", seed)
    reset_policy(expert, seed)
    actions = []
    for _ in range(steps):
        actions.append(np.asarray(expert.act(obs), dtype=np.float32))
        obs, _, terminated, truncated, _ = env.step(actions[-1])
        if terminated or truncated:
            break
    return np.array(actions)


def generate(path: Path = FINGERPRINT_FILE) -> dict[str, Any]:
    """Record the fingerprint of the current v1 and write it to ``path`` (JSON).

    Only for a fingerprint that gains a field: a changed v1 gets a new env id instead.
    """
    env = _make_env()
    try:
        actions = demonstrator_actions(env, EPISODE_SEED, EPISODE_STEPS)
        record = {
            "env_id": V1,
            "decimals": DECIMALS,
            "mujoco": mujoco.__version__,
            "resets": {str(seed): reset_fingerprint(env, seed) for seed in SEEDS},
            "episode": {
                "seed": EPISODE_SEED,
                # float32 values, written exactly (a float32 round-trips through a float64 repr).
                "actions": actions.astype(float).tolist(),
                **episode_fingerprint(env, EPISODE_SEED, actions),
            },
        }
    finally:
        env.close()
    path.write_text(json.dumps(record, indent=1) + "\n")
    return record


FROZEN = (
    "GarmentPickPlace-v1 changed ({what}): v1 is frozen so that its published figures stay "
    "reproducible. Register the changed env under a new id (GarmentPickPlace-v2) and keep v1 "
    "as it was; do not regenerate tests/data/v1_fingerprint.json."
)


@pytest.fixture(scope="module")
def recorded() -> dict[str, Any]:
    return json.loads(FINGERPRINT_FILE.read_text())


@pytest.fixture(scope="module")
def env():
    env = _make_env()
    yield env
    env.close()


def _compare(now: dict[str, Any], then: dict[str, Any], where: str) -> None:
    assert now["raw"] == then["raw"], FROZEN.format(what=f"{where}: raw numbers differ")
    changed = [key for key in then["digests"] if now["digests"].get(key) != then["digests"][key]]
    assert not changed, FROZEN.format(what=f"{where}: {', '.join(changed)}")


@pytest.mark.parametrize("seed", SEEDS)
def test_v1_reset_states_are_unchanged(env, recorded, seed):
    _compare(reset_fingerprint(env, seed), recorded["resets"][str(seed)], f"reset, seed {seed}")


def test_a_v1_demonstrator_episode_is_unchanged(env, recorded):
    episode = recorded["episode"]
    actions = np.array(episode["actions"], dtype=np.float32)
    assert actions.ndim == 2 and actions.shape[1] == 9
    now = episode_fingerprint(env, episode["seed"], actions)
    assert now["steps"] == episode["steps"], FROZEN.format(what="the episode ended sooner")
    _compare(now, episode, f"episode on seed {episode['seed']}")
    # The pinned episode covers the reach, the grasp (where v1's physics differs most from
    # v0's: noslip only in the grasp) and the start of the lift.
    assert episode["raw"]["grasped_steps"] > 0
    assert episode["raw"]["final_info"]["is_grasped"] == 1.0


def test_the_fingerprint_tells_a_one_micrometre_change_apart():
    a = np.array([[0.1, 0.2, 0.3]])
    assert digest(a) == digest(a + 1e-9)
    assert digest(a) != digest(a + 1e-6)
    assert digest(np.zeros(3)) == digest(-np.zeros(3))
    assert digest(a) != digest(a.T)


if __name__ == "__main__":
    generate(Path(sys.argv[1]) if len(sys.argv) > 1 else FINGERPRINT_FILE)
