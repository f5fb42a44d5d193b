"""dpl_aug_env: fast, smooth imitation motions by MPC data augmentation, in MuJoCo.

Importing the package registers the environments with Gymnasium (see :mod:`dpl_aug_env.envs`)
when Gymnasium is installed; :mod:`dpl_aug_env.smoothing` and :mod:`dpl_aug_env.metrics` need
only numpy, scipy and qpsolvers and work without it.
It also selects MuJoCo's headless EGL renderer (``MUJOCO_GL=egl``) unless ``MUJOCO_GL`` is
already set: set it before the first import of ``mujoco`` to choose another backend. Mesa's
software rasteriser (llvmpipe) is kept to one thread (``LP_NUM_THREADS=1``) unless that is set:
the 64 x 64 head camera gains nothing from more, and llvmpipe's worker threads slow the physics
steps between frames (``dpl-aug bench env``: bare ``mj_step`` 4.05x real time beside a rendering
env with one thread, 3.32x with the default threads; the pixels are the same).
"""

import os
import warnings

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("LP_NUM_THREADS", "1")

from dpl_aug_env._registration import register_envs

__version__ = "0.1.0"

try:
    import gymnasium  # noqa: F401
except ImportError:  # the smoothers and metrics work without it; the environments need it
    pass
else:
    register_envs()
    # Gymnasium calls every version below the newest "out of date"; v0 is kept on purpose (its
    # published figures stay reproducible) and is not deprecated.
    warnings.filterwarnings("ignore", message=r".*GarmentPickPlace-v0 is out of date.*")

__all__ = ["__version__", "register_envs"]
