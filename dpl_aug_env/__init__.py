"""dpl_aug_env: fast, smooth imitation motions by MPC data augmentation, in MuJoCo.

Importing the package registers the environments with Gymnasium (see :mod:`dpl_aug_env.envs`).
It also selects MuJoCo's headless EGL renderer (``MUJOCO_GL=egl``) unless ``MUJOCO_GL`` is
already set: set it before the first import of ``mujoco`` to choose another backend.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

from dpl_aug_env._registration import register_envs

__version__ = "0.1.0"

register_envs()

__all__ = ["__version__", "register_envs"]
