"""Zero-order hold: the raw waypoint stream, as a controller at the waypoint rate would send it."""

from __future__ import annotations

import numpy as np

from dpl_aug_env.smoothing.base import FloatArray, Setpoint, Smoother


class ZOHSmoother(Smoother):
    """Send the waypoint being headed to as the setpoint for its whole interval.

    For ticks in the interval ``(i T, (i + 1) T]`` after :meth:`set_reference` the position
    setpoint is ``waypoints[i]`` (the target first, then the preview), held; after the last
    waypoint it stays there. Positions are clipped to the position bounds; velocity and
    acceleration are reported as zero (a held position has no feed-forward). Velocity and
    acceleration bounds are not enforced: this is the unsmoothed stream.

    Parameters
    ----------
    n_joints, control_period, bounds
        See :class:`~dpl_aug_env.smoothing.base.Smoother`.
    """

    name = "zoh"

    def _reset(self, position: FloatArray, velocity: FloatArray) -> None:
        self._zeros = np.zeros(self.n_joints)

    def _tick(self) -> Setpoint:
        k = self._ref.ticks
        pos, _ = self._ref.grid(max(k, self._ref.ticks_per_interval()), "zoh")
        position = self.bounds.clip_position(pos[k - 1])
        return Setpoint(position, self._zeros.copy(), self._zeros.copy())
