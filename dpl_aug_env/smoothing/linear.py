"""Linear interpolation between waypoints: the paper's baseline."""

from __future__ import annotations

import numpy as np

from dpl_aug_env.smoothing.base import FloatArray, Setpoint, Smoother


class LinearSmoother(Smoother):
    """Interpolate linearly from the current reference position to the waypoints.

    The setpoint follows :class:`~dpl_aug_env.smoothing.base.ReferenceTrack` in ``"linear"``
    mode: from where the reference is when :meth:`set_reference` is called (the previous
    waypoint when the number of ticks per waypoint is an integer) to ``waypoints[0]`` in
    ``waypoint_period`` seconds, then on through the preview, then holding the last waypoint.
    The velocity is the segment's slope [rad/s]; the acceleration is reported as zero (it is zero
    inside a segment; the kinks at the waypoints are velocity steps). Positions are clipped to
    the position bounds; velocity and acceleration bounds are not enforced.

    Parameters
    ----------
    n_joints, control_period, bounds
        See :class:`~dpl_aug_env.smoothing.base.Smoother`.
    """

    name = "linear"

    def _reset(self, position: FloatArray, velocity: FloatArray) -> None:
        self._zeros = np.zeros(self.n_joints)

    def _tick(self) -> Setpoint:
        k = self._ref.ticks
        pos, vel = self._ref.grid(max(k, self._ref.ticks_per_interval()), "linear")
        position = self.bounds.clip_position(pos[k - 1])
        return Setpoint(position, vel[k - 1].copy(), self._zeros.copy())
