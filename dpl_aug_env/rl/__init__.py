"""Reinforcement-learning baselines with stable-baselines3 (the ``rl`` extra).

* :mod:`dpl_aug_env.rl.envs`: the reach-and-grasp variant's factory
  (``dpl_aug_env/GarmentReachGrasp-v0``), action normalisation of the main task for SB3
  (:func:`normalized`), picklable env thunks for vector envs (:func:`env_factory`);
* :mod:`dpl_aug_env.rl.train`: PPO / SAC training with checkpoints and resume, evaluation with
  Table I's motion metrics, learning curves (the ``dpl-aug rl`` subcommands are in
  :mod:`dpl_aug_env.cli.rl`).

Importing this package does not import stable-baselines3; the functions that need it do.
"""

from dpl_aug_env.rl.envs import (
    REACH_GRASP_ID,
    REACH_GRASP_STEPS,
    env_factory,
    make_reach_grasp_env,
    normalized,
)

__all__ = [
    "REACH_GRASP_ID",
    "REACH_GRASP_STEPS",
    "env_factory",
    "make_reach_grasp_env",
    "normalized",
]
