"""Online jerk-limited trajectory generation with Ruckig (optional dependency).

This is what a robotics user would reach for instead of an MPC: at each waypoint Ruckig plans
the time-optimal jerk-limited motion from the current state to the waypoint, no earlier than
the waypoint's time, and the smoother samples it at the control period.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from dpl_aug_env.smoothing.base import (
    FloatArray,
    JointBounds,
    MissingDependencyError,
    Setpoint,
    Smoother,
    _as_vector,
)


def _import_ruckig() -> Any:
    try:
        import ruckig
    except ImportError as exc:
        raise MissingDependencyError(
            "the 'ruckig' smoother needs the ruckig package: pip install dpl-aug-env[bench]"
        ) from exc
    return ruckig


class RuckigSmoother(Smoother):
    """Jerk-limited, time-synchronised state-to-state motion to each waypoint (Ruckig).

    At every :meth:`set_reference` the target becomes ``waypoints[0]`` (clipped to the position
    bounds) with the finite-difference reference velocity at that waypoint
    (``(waypoints[1] - anchor) / (2 T)`` with a preview, ``(waypoints[0] - anchor) / T``
    without; clipped to the velocity bound) and zero acceleration, to be reached no earlier than
    ``T = waypoint_period`` (Ruckig's ``minimum_duration``). Every tick advances Ruckig's
    trajectory by one control period; once the waypoint is reached without a new one, the
    target velocity is set to zero so that the motion settles on the waypoint. Velocity,
    acceleration and jerk limits are enforced by Ruckig; positions are clipped to the position
    bounds (the community version of Ruckig has no position limits). If Ruckig reports an error
    the previous setpoint is held with zero velocity and acceleration (counted as a fallback).

    Parameters
    ----------
    n_joints, control_period, bounds
        See :class:`~dpl_aug_env.smoothing.base.Smoother`.
    velocity_max, acceleration_max : float or array_like, shape (n_joints,), optional
        Limits [rad/s], [rad/s²]; default: the bounds' (which must then be finite).
    jerk_max : float or array_like, shape (n_joints,), optional
        Jerk limit [rad/s³]; default ``20 * acceleration_max`` (the acceleration limit is reached
        in 50 ms).

    Raises
    ------
    MissingDependencyError
        If ruckig is not installed (``pip install dpl-aug-env[bench]``).
    ValueError
        If a limit is missing, infinite or not positive.
    """

    name = "ruckig"

    def __init__(
        self,
        n_joints: int,
        control_period: float = 0.005,
        bounds: JointBounds | None = None,
        *,
        velocity_max: ArrayLike | None = None,
        acceleration_max: ArrayLike | None = None,
        jerk_max: ArrayLike | None = None,
    ) -> None:
        super().__init__(n_joints, control_period, bounds)
        ruckig = _import_ruckig()
        n = self.n_joints
        vmax = _as_vector(
            self.bounds.velocity_max if velocity_max is None else velocity_max, n, "velocity_max"
        )
        amax = _as_vector(
            self.bounds.acceleration_max if acceleration_max is None else acceleration_max,
            n,
            "acceleration_max",
        )
        jmax = _as_vector(20.0 * amax if jerk_max is None else jerk_max, n, "jerk_max")
        for label, arr in (("velocity_max", vmax), ("acceleration_max", amax), ("jerk_max", jmax)):
            if not (np.isfinite(arr).all() and (arr > 0).all()):
                raise ValueError(
                    f"ruckig needs finite positive {label} for every joint (give bounds or "
                    f"{label}=...), got {arr.tolist()}"
                )
        self._vmax, self._amax, self._jmax = vmax, amax, jmax
        self._ruckig = ruckig
        self._otg = ruckig.Ruckig(n, self.control_period)
        self._inp = ruckig.InputParameter(n)
        self._out = ruckig.OutputParameter(n)

    def _reset(self, position: FloatArray, velocity: FloatArray) -> None:
        n = self.n_joints
        inp = self._inp
        vel = np.clip(velocity, -self._vmax, self._vmax)
        inp.current_position = position.tolist()
        inp.current_velocity = vel.tolist()
        inp.current_acceleration = [0.0] * n
        inp.target_position = position.tolist()
        inp.target_velocity = [0.0] * n
        inp.target_acceleration = [0.0] * n
        inp.max_velocity = self._vmax.tolist()
        inp.max_acceleration = self._amax.tolist()
        inp.max_jerk = self._jmax.tolist()
        inp.minimum_duration = None
        self._otg.reset()
        self._last = (position.copy(), vel, np.zeros(n))

    def _on_reference(self) -> None:
        ref = self._ref
        anchor, target = ref.seq[0], ref.seq[1]
        if ref.seq.shape[0] > 2:
            v_end = (ref.seq[2] - anchor) / (2.0 * ref.period)
        else:
            v_end = (target - anchor) / ref.period
        inp = self._inp
        inp.target_position = self.bounds.clip_position(target).tolist()
        inp.target_velocity = np.clip(v_end, -self._vmax, self._vmax).tolist()
        inp.target_acceleration = [0.0] * self.n_joints
        inp.minimum_duration = ref.period

    def _update(self) -> Any:
        """Run Ruckig's update; its exceptions become a result that is not Working/Finished."""
        try:
            return self._otg.update(self._inp, self._out)
        except self._ruckig.RuckigError as error:
            return f"error: {str(error).strip().splitlines()[0]}"

    def _tick(self) -> Setpoint:
        ok = (self._ruckig.Result.Working, self._ruckig.Result.Finished)
        result = self._update()
        if result not in ok and self._inp.minimum_duration is not None:
            # Synchronising on the waypoint period can be infeasible (the target velocity is not
            # reachable in time); the time-optimal trajectory to the same target usually is.
            self._tick_fallback = True
            self._tick_status = f"unsynchronised[{result}]"
            self._inp.minimum_duration = None
            result = self._update()
        if result not in ok:
            # Stop where the last setpoint was and start again from rest.
            self._tick_fallback = True
            self._tick_status = f"hold[{result}]"
            pos = self._last[0]
            zeros = np.zeros(self.n_joints)
            self._inp.current_position = pos.tolist()
            self._inp.current_velocity = zeros.tolist()
            self._inp.current_acceleration = zeros.tolist()
            self._last = (pos, zeros, zeros)
            return Setpoint(pos.copy(), zeros, zeros.copy())
        if result == self._ruckig.Result.Finished:
            # The waypoint is reached and no new one came: settle on it instead of looping
            # around it at the end velocity.
            self._inp.target_velocity = [0.0] * self.n_joints
            self._inp.minimum_duration = None
        out = self._out
        pos = self.bounds.clip_position(np.asarray(out.new_position, dtype=float))
        vel = np.asarray(out.new_velocity, dtype=float)
        acc = np.asarray(out.new_acceleration, dtype=float)
        out.pass_to_input(self._inp)
        self._last = (pos, vel, acc)
        return Setpoint(pos.copy(), vel.copy(), acc.copy())
