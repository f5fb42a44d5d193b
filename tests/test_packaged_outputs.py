"""Each packaged checkpoint's outputs, by value, on recorded frames and joint states.

``tests/data/packaged_outputs.npz`` holds, per env (v0 and v1), :data:`FRAMES` head-camera
frames (64 x 64 x 3 uint8) and joint states (9,) of the demonstrator's episode of seed 0, every
:data:`EVERY` steps from its reset, and, per packaged checkpoint, the ``act`` (9,) and the
5-step ``reference`` (5, 9) the checkpoint returns on them in sequence (reset on the first
frame; at each frame ``reference`` first, which leaves the state alone, then ``act``). They were
recorded with :func:`record` on an AMD EPYC with the suite's kernel pins (``tests/conftest.py``)::

    PYTHONPATH=. python -c "import tests.test_packaged_outputs as t; t.record()"

This guards against **unchanged behaviour**: a checkpoint file replaced, its loading, the
normalisation, the recurrent state or the policy's arithmetic changed by a refactor all move
these outputs by far more than :data:`TOLERANCE`. It says nothing of **correctness**: the
values are what the code computed when they were recorded, right or wrong. The frames are
inputs read from the file, so the renderer is not part of the check. A failure after a
deliberate change (a new checkpoint, a changed model) is fixed by recording again and saying
why in the commit; the manifest (``policies/checkpoints/manifest.json``) records each file's
SHA-256 beside it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from dpl_aug_env._registration import V0_ENV_ID, V1_ENV_ID
from dpl_aug_env.policies import SARNNPolicy
from dpl_aug_env.policies.checkpoint import CHECKPOINT_DIR, file_sha256, packaged_checkpoints

FIXTURE = Path(__file__).parent / "data" / "packaged_outputs.npz"
FRAMES = 12
EVERY = 5
HORIZON = 5
TOLERANCE = 1e-4
"""[rad, gripper m]: what CPU kernels may move an output by (the v0 open-loop check's)."""
ENVS = {"v0": V0_ENV_ID, "v1": V1_ENV_ID}


def _env_key(env_id: str) -> str:
    (key,) = [k for k, v in ENVS.items() if v == env_id]
    return key


def record_frames(env_id: str) -> tuple[np.ndarray, np.ndarray]:
    """Return the demonstrator's frames (FRAMES, 64, 64, 3) and joints (FRAMES, 9) on seed 0."""
    import gymnasium as gym

    from dpl_aug_env.policies.factory import make_policy

    env = gym.make(env_id, obs_mode="pixels")
    try:
        obs, _ = env.reset(seed=0)
        expert = make_policy("expert", env, seed=0)
        expert.reset()
        frames, joints = [], []
        for step in range(FRAMES * EVERY):
            if step % EVERY == 0:
                frames.append(obs["pixels"].copy())
                joints.append(np.asarray(obs["agent_pos"], np.float32).copy())
            obs, *_ = env.step(expert.act(obs))
    finally:
        env.close()
    return np.stack(frames), np.stack(joints)


def outputs(path: Path, frames: np.ndarray, joints: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return a checkpoint's ``act`` (n, 9) and ``reference`` (n, 5, 9) on the frames in turn."""
    policy = SARNNPolicy(path)
    policy.reset()
    acts, references = [], []
    for pixels, agent_pos in zip(frames, joints, strict=True):
        obs = {"pixels": pixels, "agent_pos": agent_pos}
        references.append(policy.reference(obs, HORIZON))
        acts.append(policy.act(obs))
    return np.stack(acts).astype(np.float64), np.stack(references).astype(np.float64)


def record() -> None:
    """Record :data:`FIXTURE` with the current code and the packaged checkpoints."""
    arrays: dict[str, np.ndarray] = {}
    for key, env_id in ENVS.items():
        arrays[f"{key}_frames"], arrays[f"{key}_joints"] = record_frames(env_id)
    for entry in packaged_checkpoints():
        key = _env_key(entry.env_id)
        act, reference = outputs(entry.path, arrays[f"{key}_frames"], arrays[f"{key}_joints"])
        arrays[f"{entry.name}:act"], arrays[f"{entry.name}:reference"] = act, reference
        arrays[f"{entry.name}:sha256"] = np.array(entry.sha256)
    FIXTURE.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(FIXTURE, **arrays)


@pytest.fixture(scope="module")
def recorded():
    with np.load(FIXTURE) as data:
        return {key: data[key] for key in data.files}


def test_the_fixture_holds_every_packaged_checkpoint(recorded):
    names = {key.split(":")[0] for key in recorded if ":" in key}
    assert names == {p.name for p in CHECKPOINT_DIR.glob("*.pt")}
    for key in ENVS:
        assert recorded[f"{key}_frames"].shape == (FRAMES, 64, 64, 3)
        assert recorded[f"{key}_joints"].shape == (FRAMES, 9)


@pytest.mark.parametrize("entry", packaged_checkpoints(), ids=lambda e: e.name)
def test_a_packaged_checkpoint_gives_its_recorded_outputs(entry, recorded):
    """Unchanged behaviour, not correctness: see the module docstring."""
    assert str(recorded[f"{entry.name}:sha256"]) == file_sha256(entry.path)
    key = _env_key(entry.env_id)
    act, reference = outputs(entry.path, recorded[f"{key}_frames"], recorded[f"{key}_joints"])
    np.testing.assert_allclose(act, recorded[f"{entry.name}:act"], rtol=0, atol=TOLERANCE)
    np.testing.assert_allclose(
        reference, recorded[f"{entry.name}:reference"], rtol=0, atol=TOLERANCE
    )
    # Row 0 of a reference is the act of the same state; the outputs move with the frames.
    np.testing.assert_allclose(reference[:, 0], act, rtol=0, atol=1e-6)
    assert np.ptp(act, axis=0).max() > 10 * TOLERANCE


def test_the_three_checkpoints_differ_on_the_same_frames(recorded):
    v1 = [e.name for e in packaged_checkpoints() if e.env_id == V1_ENV_ID]
    assert len(v1) == 2
    a, b = (recorded[f"{name}:act"] for name in v1)
    assert np.abs(a - b).max() > 100 * TOLERANCE
