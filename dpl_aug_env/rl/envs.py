"""Environment factories for reinforcement learning.

The reach-and-grasp variant, SB3-ready action normalisation of the main task, and seeded
vector environments.

Action normalisation (SB3 expects a symmetric Box, ideally [-1, 1]):

* the main task's action is absolute joint targets in the joint ranges; :func:`normalized`
  puts Gymnasium's ``RescaleAction`` to [-1, 1] *outside* any
  :class:`~dpl_aug_env.wrappers.SpeedSmoothingWrapper` (which must wrap the env directly), so
  -1 and 1 are each joint's range limits and the gripper's closed and open;
* the reach-and-grasp variant registered for RL takes a 4-D action already in [-1, 1]
  (:class:`~dpl_aug_env.envs.reach_grasp.CartesianDeltaAction`: pinch-point displacement of up
  to 3 cm per axis per step, and the gripper opening).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import gymnasium as gym
import numpy as np

from dpl_aug_env.envs.reach_grasp import CartesianDeltaAction, GarmentReachGraspEnv
from dpl_aug_env.wrappers import SpeedSmoothingWrapper

REACH_GRASP_ID = "dpl_aug_env/GarmentReachGrasp-v0"
"""The registered reach-and-grasp variant (Cartesian action, optional smoother)."""

REACH_GRASP_STEPS = 50
"""Episode length of the reach-and-grasp variant [steps] (5 s at 10 Hz)."""

ACTION_MODES = ("cartesian", "joint")


def make_reach_grasp_env(
    action: str = "cartesian",
    smoother: str | None = None,
    speed: float = 1.0,
    smoother_options: Mapping[str, Any] | None = None,
    max_step: float = 0.03,
    **env_kwargs: Any,
) -> gym.Env:
    """Build the reach-and-grasp env (the entry point of ``dpl_aug_env/GarmentReachGrasp-v0``).

    Parameters
    ----------
    action : {"cartesian", "joint"}
        ``cartesian``: the normalised 4-D action of :class:`CartesianDeltaAction`; ``joint``:
        the main env's absolute (9,) joint targets.
    smoother : str, optional
        Put a :class:`~dpl_aug_env.wrappers.SpeedSmoothingWrapper` with this smoother (e.g.
        ``"mpc"``, ``"linear"``) between the env and the action wrapper, so that the agent's
        commanded targets are smoothed tick by tick; None: the env's own linear interpolation.
    speed : float
        Speed multiplier of the smoothing wrapper (ignored without smoother).
    smoother_options : mapping, optional
        Options of the smoother (see :func:`dpl_aug_env.smoothing.make_smoother`).
    max_step : float
        Largest pinch-point displacement per step and axis of the Cartesian action [m].
    **env_kwargs
        Passed to :class:`~dpl_aug_env.envs.reach_grasp.GarmentReachGraspEnv`.
    """
    if action not in ACTION_MODES:
        raise ValueError(f"action must be one of {ACTION_MODES}, got {action!r}")
    env: gym.Env = GarmentReachGraspEnv(**env_kwargs)
    if smoother is not None:
        env = SpeedSmoothingWrapper(
            env, speed=speed, smoother=smoother, **dict(smoother_options or {})
        )
    if action == "cartesian":
        env = CartesianDeltaAction(env, max_step=max_step)
    return env


def normalized(env: gym.Env) -> gym.Env:
    """Rescale an absolute joint-target action space to [-1, 1] for SB3.

    Parameters
    ----------
    env : gymnasium.Env
        The main env or a variant, bare, from ``gym.make``, or in a ``SpeedSmoothingWrapper``
        (the rescaling goes outside it).

    Returns
    -------
    gymnasium.Env
        ``RescaleAction(env, -1, 1)``: float32 (9,) in [-1, 1]; ``-1``/``1`` map to the lower
        and upper joint limits [rad] and the gripper closed/open (0 / 0.12 m).
    """
    return gym.wrappers.RescaleAction(
        env,
        np.full(env.action_space.shape, -1.0, np.float32),
        np.ones(env.action_space.shape, np.float32),
    )


def env_factory(
    env_id: str = REACH_GRASP_ID, seed: int = 0, rank: int = 0, **kwargs: Any
) -> Callable[[], gym.Env]:
    """Return a picklable thunk building ``gym.make(env_id, **kwargs)`` for a vector env.

    The thunk does not seed: seeding is the vector env's (``SubprocVecEnv.seed(seed)`` gives
    worker ``i`` the seed ``seed + i``; Gymnasium's ``reset(seed=seed)`` does the same), so two
    vector envs built with the same seed produce the same observations. ``seed`` and ``rank``
    only seed the action space, for reproducible ``action_space.sample()``.
    """

    def thunk() -> gym.Env:
        import dpl_aug_env  # noqa: F401  (registers the ids in a spawned worker)

        env = gym.make(env_id, **kwargs)
        env.action_space.seed(seed + rank)
        return env

    return thunk
