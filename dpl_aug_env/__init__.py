"""dpl_aug_env: fast, smooth imitation motions by MPC data augmentation, in MuJoCo.

Importing the package registers the environments with Gymnasium (see :mod:`dpl_aug_env.envs`).
"""

from dpl_aug_env._registration import register_envs

__version__ = "0.1.0"

register_envs()

__all__ = ["__version__", "register_envs"]
