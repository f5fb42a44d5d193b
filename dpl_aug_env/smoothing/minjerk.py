"""Minimum-jerk (quintic) interpolation between waypoints, re-planned at each waypoint."""

from __future__ import annotations

import numpy as np

from dpl_aug_env.smoothing.base import FloatArray, Setpoint, Smoother


def quintic_coefficients(
    p0: FloatArray,
    v0: FloatArray,
    a0: FloatArray,
    p1: FloatArray,
    v1: FloatArray,
    a1: FloatArray,
    duration: float,
) -> FloatArray:
    """Coefficients of the quintic joining two states in ``duration`` seconds.

    The quintic ``p(τ) = Σ_i c_i τ^i`` (``0 <= τ <= duration``) is the minimum-jerk curve
    (Flash & Hogan, 1985) with ``p, p', p''`` equal to ``(p0, v0, a0)`` at ``τ = 0`` and to
    ``(p1, v1, a1)`` at ``τ = duration``.

    Parameters
    ----------
    p0, v0, a0, p1, v1, a1 : ndarray, shape (n,)
        Boundary positions [rad], velocities [rad/s] and accelerations [rad/s²].
    duration : float
        Duration [s], > 0.

    Returns
    -------
    ndarray, shape (6, n)
        ``c_0 ... c_5`` per joint.
    """
    t = duration
    d = p1 - p0 - v0 * t - 0.5 * a0 * t * t
    dv = v1 - v0 - a0 * t
    da = a1 - a0
    c = np.empty((6, p0.shape[0]))
    c[0] = p0
    c[1] = v0
    c[2] = 0.5 * a0
    c[3] = (10.0 * d - 4.0 * dv * t + 0.5 * da * t * t) / t**3
    c[4] = (-15.0 * d + 7.0 * dv * t - da * t * t) / t**4
    c[5] = (6.0 * d - 3.0 * dv * t + 0.5 * da * t * t) / t**5
    return c


class MinJerkSmoother(Smoother):
    """Quintic (minimum-jerk) segments from the current state to each new waypoint.

    At every :meth:`set_reference` it plans a quintic from the current setpoint state (position,
    velocity, acceleration: continuous, so the output is C²) to ``waypoints[0]`` reached in
    ``waypoint_period`` seconds, with end acceleration zero and end velocity the finite difference
    of the reference: ``(waypoints[1] - anchor) / (2 T)`` with a preview, ``(waypoints[0] -
    anchor) / T`` without one (``anchor`` is the reference position when the waypoint arrived).
    Ticks past the end of the segment (when the caller runs one tick more than ``T / Δk``)
    continue at the end velocity; ticks before the first reference hold the start position.
    Positions are clipped to the position bounds; velocity and acceleration bounds are not
    enforced. The acceleration is the quintic's second derivative.

    Parameters
    ----------
    n_joints, control_period, bounds
        See :class:`~dpl_aug_env.smoothing.base.Smoother`.
    """

    name = "minjerk"

    def _reset(self, position: FloatArray, velocity: FloatArray) -> None:
        n = self.n_joints
        self._pos = position.copy()
        self._vel = velocity.copy()
        self._acc = np.zeros(n)
        self._coef = np.zeros((6, n))
        self._coef[0] = position
        self._duration = np.inf  # hold the start position until the first reference

    def _on_reference(self) -> None:
        ref = self._ref
        period = ref.period
        anchor, target = ref.seq[0], ref.seq[1]
        if ref.seq.shape[0] > 2:
            v_end = (ref.seq[2] - anchor) / (2.0 * period)
        else:
            v_end = (target - anchor) / period
        self._coef = quintic_coefficients(
            self._pos, self._vel, self._acc, target, v_end, np.zeros(self.n_joints), period
        )
        self._duration = period

    def _tick(self) -> Setpoint:
        tau = self._ref.ticks * self.control_period
        c = self._coef
        if tau <= self._duration:
            pos = c[0] + tau * (c[1] + tau * (c[2] + tau * (c[3] + tau * (c[4] + tau * c[5]))))
            vel = c[1] + tau * (
                2.0 * c[2] + tau * (3.0 * c[3] + tau * (4.0 * c[4] + tau * 5.0 * c[5]))
            )
            acc = 2.0 * c[2] + tau * (6.0 * c[3] + tau * (12.0 * c[4] + tau * 20.0 * c[5]))
        else:
            te = self._duration
            p_end = c[0] + te * (c[1] + te * (c[2] + te * (c[3] + te * (c[4] + te * c[5]))))
            vel = c[1] + te * (2.0 * c[2] + te * (3.0 * c[3] + te * (4.0 * c[4] + te * 5.0 * c[5])))
            pos = p_end + (tau - te) * vel
            acc = np.zeros(self.n_joints)
        pos = self.bounds.clip_position(pos)
        self._pos, self._vel, self._acc = pos, vel, acc
        return Setpoint(pos.copy(), vel.copy(), acc.copy())
