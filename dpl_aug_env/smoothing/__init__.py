"""Smoothers: turn a stream of waypoints into setpoints at the control rate.

Only numpy, scipy and qpsolvers are needed (``ruckig`` is imported when its smoother is made).

>>> from dpl_aug_env.smoothing import list_smoothers, make_smoother
>>> "mpc" in list_smoothers()
True
>>> s = make_smoother("linear", n_joints=2, control_period=0.01)
>>> s.reset([0.0, 0.0])
>>> s.set_reference([[0.1, -0.2]], waypoint_period=0.05)
>>> [round(float(v), 3) for v in s.tick().position]
[0.02, -0.04]
"""

from __future__ import annotations

from typing import Any

from dpl_aug_env.smoothing.base import (
    JointBounds,
    MissingDependencyError,
    ReferenceTrack,
    Setpoint,
    Smoother,
    TickStats,
)
from dpl_aug_env.smoothing.linear import LinearSmoother
from dpl_aug_env.smoothing.minjerk import MinJerkSmoother
from dpl_aug_env.smoothing.mpc import CondensedMPC, MPCSmoother, MPCWeights, installed_backends
from dpl_aug_env.smoothing.ruckig_ import RuckigSmoother
from dpl_aug_env.smoothing.zoh import ZOHSmoother

_REGISTRY: dict[str, type[Smoother]] = {
    cls.name: cls
    for cls in (ZOHSmoother, LinearSmoother, MinJerkSmoother, RuckigSmoother, MPCSmoother)
}


def list_smoothers() -> list[str]:
    """Names accepted by :func:`make_smoother`."""
    return list(_REGISTRY)


def make_smoother(
    name: str,
    n_joints: int,
    control_period: float = 0.005,
    bounds: JointBounds | None = None,
    **options: Any,
) -> Smoother:
    """Create a smoother by name.

    Parameters
    ----------
    name : str
        One of :func:`list_smoothers`: ``zoh``, ``linear``, ``minjerk``, ``ruckig``, ``mpc``.
    n_joints : int
        Number of joints.
    control_period : float, default 0.005
        Δk [s] between setpoints.
    bounds : JointBounds, optional
        Joint limits (``None``: unbounded).
    **options
        Smoother-specific options (see each class, e.g. :class:`MPCSmoother`).

    Raises
    ------
    ValueError
        For an unknown name (the message lists the known ones), an option the smoother does not
        take (the message lists those it takes) or a bad option value.
    MissingDependencyError
        When an optional dependency (ruckig, a QP backend) is missing.
    """
    try:
        cls = _REGISTRY[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown smoother {name!r}; known: {list_smoothers()}") from None
    import inspect

    parameters = inspect.signature(cls).parameters
    if not any(p.kind is inspect.Parameter.VAR_KEYWORD for p in parameters.values()):
        taken = [p for p in parameters if p not in ("n_joints", "control_period", "bounds")]
        unknown = sorted(set(options) - set(taken))
        if unknown:
            raise ValueError(
                f"the {name} smoother takes no option {', '.join(map(repr, unknown))}; "
                f"its options: {', '.join(taken) or 'none'}"
            )
    return cls(n_joints, control_period, bounds, **options)


__all__ = [
    "CondensedMPC",
    "JointBounds",
    "LinearSmoother",
    "MPCSmoother",
    "MPCWeights",
    "MinJerkSmoother",
    "MissingDependencyError",
    "ReferenceTrack",
    "RuckigSmoother",
    "Setpoint",
    "Smoother",
    "TickStats",
    "ZOHSmoother",
    "installed_backends",
    "list_smoothers",
    "make_smoother",
]
