"""Change the grasp's physics of a built garment env in place: the finger pads' width.

A registered env's pads are what ``robot.xml`` says; a study of the grasp widens them after
``gym.make`` (:func:`set_pad_half_width`). No registered env id changes. Shared by
``studies/grasp_physics`` and ``studies/trace_grasp``; not part of the package.
"""

from __future__ import annotations

import numpy as np


def set_pad_half_width(env, half_width: float) -> None:
    """Make both finger pads of ``env`` ``half_width`` [m] wide across the fingers, in place.

    The bounds the collision phases test against (``geom_rbound``, ``geom_aabb``) follow.

    Parameters
    ----------
    env : gymnasium.Env
        Any wrapper around a :class:`~dpl_aug_env.envs.garment_pick_place.GarmentPickPlaceEnv`.
    half_width : float
        Half width of each pad along the hand's x axis [m] (v0's and v1's: 0.012), in
        (0, 0.05].

    Raises
    ------
    ValueError
        For a half width out of (0, 0.05] m.
    """
    number = isinstance(half_width, int | float) and not isinstance(half_width, bool)
    if not (number and 0 < half_width <= 0.05):
        raise ValueError(f"half_width must be in (0, 0.05] m, got {half_width!r}")
    base = env.unwrapped
    model = base.model
    for pad in base.finger_pad_geoms:
        model.geom_size[pad, 0] = half_width
        model.geom_rbound[pad] = float(np.linalg.norm(model.geom_size[pad]))
        model.geom_aabb[pad, 3:] = model.geom_size[pad]


__all__ = ["set_pad_half_width"]
