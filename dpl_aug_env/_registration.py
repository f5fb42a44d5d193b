"""Registration of the package's environments with Gymnasium."""

from __future__ import annotations

V0_ENV_ID = "dpl_aug_env/GarmentPickPlace-v0"
"""The garment task as first published (its figures stay reproducible)."""
V1_ENV_ID = "dpl_aug_env/GarmentPickPlace-v1"
"""The garment task with its look, build and place drawn per reset."""
V0_SMOOTH_ENV_ID = "dpl_aug_env/GarmentPickPlaceSmooth-v0"
"""v0 played at a speed multiplier through a smoother."""
ENV_IDS = (
    V0_ENV_ID,
    V1_ENV_ID,
    V0_SMOOTH_ENV_ID,
    "dpl_aug_env/GarmentReachGrasp-v0",
)
"""Every environment id this package registers."""
DEFAULT_ENV_ID = V1_ENV_ID
"""The garment task every command runs unless told otherwise (``--env ID``)."""


def register_envs() -> None:
    """Register the environments (idempotent).

    ``import dpl_aug_env`` calls this, and ``gym.make("dpl_aug_env:dpl_aug_env/...")`` imports
    the package first, so users rarely call it themselves.
    """
    import gymnasium as gym

    registry = gym.envs.registration.registry
    if V0_ENV_ID not in registry:
        gym.register(
            id=V0_ENV_ID,
            entry_point="dpl_aug_env.envs.garment_pick_place:GarmentPickPlaceEnv",
            max_episode_steps=400,
        )
    if V1_ENV_ID not in registry:
        # v0 with the garment's place, look and build, the basket, the drum and the light drawn
        # per reset: a task that needs the camera. 60 s: a demonstrator at a person's pace has
        # time for three grasps.
        gym.register(
            id=V1_ENV_ID,
            entry_point="dpl_aug_env.envs.garment_pick_place_v1:GarmentPickPlaceV1Env",
            max_episode_steps=600,
        )
    if V0_SMOOTH_ENV_ID not in registry:
        # The same task played at a speed multiplier through a smoother (MPC by default).
        gym.register(
            id=V0_SMOOTH_ENV_ID,
            entry_point="dpl_aug_env.wrappers.speed_smoothing:make_smoothed_env",
            max_episode_steps=400,
            kwargs={"speed": 2.0, "smoother": "mpc"},
        )
    if "dpl_aug_env/GarmentReachGrasp-v0" not in registry:
        # The easier RL variant: pinch a garment hanging on a rail, 4-D Cartesian action in
        # [-1, 1], 5 s episodes; smoother="mpc" puts the MPC between the agent and the servo.
        gym.register(
            id="dpl_aug_env/GarmentReachGrasp-v0",
            entry_point="dpl_aug_env.rl.envs:make_reach_grasp_env",
            max_episode_steps=50,
        )
