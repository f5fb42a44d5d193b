"""Scripted demonstrator: solves the garment task from privileged state with DLS inverse kinematics.

It stands in for the paper's human teleoperator. At reset it reads the settled garment's
vertices, picks a pinch point, and plans keyframes (approach through the door, descend, pinch,
pull out, carry over the basket, release, return home). Each keyframe is solved by
damped-least-squares IK on MuJoCo's Jacobians (:class:`~dpl_aug_env.envs.kinematics.ArmIK`);
between keyframes the joints follow a minimum-jerk profile, sampled every policy period (10 Hz).

``style="human"`` (the default) moves like teleoperation: slower, with hesitations before
delicate phases and small jitter on the targets. ``style="clean"`` gives the same motion
without hesitations or jitter.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dpl_aug_env.envs import scene
from dpl_aug_env.envs.garment_pick_place import HOME_POSTURE, GarmentPickPlaceEnv
from dpl_aug_env.envs.kinematics import ArmIK
from dpl_aug_env.robot import GRIPPER_OPENING_RANGE, N_ARM_JOINTS

STYLES = ("human", "clean")
HOME = "home"
"""Keyframe position meaning the arm's home posture."""

GRIPPER_OPEN = 0.09
"""Gripper opening while approaching the garment [m]."""
GRIPPER_RELEASE = GRIPPER_OPENING_RANGE[1]
"""Gripper opening to let go: fully open, so a crumpled garment does not stay wedged [m]."""
GRIPPER_CLOSED = GRIPPER_OPENING_RANGE[0]
TREMOR_STD = 0.004
"""Standard deviation of the operator's jitter on every arm joint target [rad]."""
TREMOR_CORRELATION = 0.7
"""Correlation of the jitter from one 10 Hz target to the next."""
PINCH_DEPTH = 0.02
"""How far below the chosen garment point the fingertips close [m]."""
PINCH_FLOOR_CLEARANCE = 0.008
"""Smallest height of the pinch point above the drum's floor [m]."""


def hand_tremor(rng: np.random.Generator, n: int) -> np.ndarray:
    """Slow, correlated jitter of an operator's hand: AR(1) noise, shape (n, 8) [rad].

    Draws from ``rng`` in a fixed order (the shocks, then the initial state), so a seeded
    demonstrator's plan is reproducible.
    """
    keep = TREMOR_CORRELATION
    shocks = rng.normal(0.0, TREMOR_STD * np.sqrt(1 - keep**2), (n, N_ARM_JOINTS))
    noise = np.empty_like(shocks)
    state = rng.normal(0.0, TREMOR_STD, N_ARM_JOINTS)
    for t in range(n):
        state = keep * state + shocks[t]
        noise[t] = state
    return noise


def _pitch(angle: float) -> np.ndarray:
    """Rotation about the world y axis; negative angles point the fingers forward [rad]."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


@dataclass(frozen=True)
class _Keyframe:
    """A pose to reach: pinch position [m], orientation, gripper opening [m], durations [s].

    A keyframe without position keeps the arm where it is, turned by ``wrist_roll`` [rad];
    ``position=HOME`` returns to the home posture.
    """

    position: tuple[float, float, float] | str | None
    rotation: np.ndarray | None
    gripper: float
    move_time: float
    hold_time: float = 0.0
    delicate: bool = False
    wrist_roll: float = 0.0


class ScriptedDemonstrator:
    """A policy that solves ``GarmentPickPlace`` from the simulator's privileged state.

    Parameters
    ----------
    env : gymnasium.Env
        The environment it acts in (any wrapper around a :class:`GarmentPickPlaceEnv`); the
        demonstrator reads the garment's vertices from the unwrapped env at :meth:`reset`.
    style : {"human", "clean"}
        ``human``: teleoperation-like timing with hesitations and jitter; ``clean``: neither.
    seed : int, optional
        Seed of the demonstrator's own randomness (hesitations, jitter, timing).
    speed : float
        Scales every move and hold duration by ``1 / speed``; 1 is the human pace.

    Notes
    -----
    Call :meth:`reset` after each ``env.reset``; :meth:`act` then returns one 9-vector of
    joint targets (8 arm joints [rad], gripper opening [m]) per policy step, and keeps
    returning the home posture once the plan is finished.
    """

    def __init__(
        self,
        env,
        style: str = "human",
        seed: int | None = None,
        speed: float = 1.0,
    ) -> None:
        if style not in STYLES:
            raise ValueError(f"style must be one of {STYLES}, got {style!r}")
        if not (np.isfinite(speed) and speed > 0):
            raise ValueError(f"speed must be a positive number, got {speed!r}")
        base = env.unwrapped
        if not isinstance(base, GarmentPickPlaceEnv):
            raise ValueError(
                f"ScriptedDemonstrator needs a GarmentPickPlaceEnv, got {type(base).__name__}"
            )
        self.env = base
        self.style = style
        self.speed = float(speed)
        self.ik = ArmIK(base.model)
        self._rng = np.random.default_rng(seed)
        self._plan: np.ndarray = np.empty((0, N_ARM_JOINTS + 1))
        self._index = 0
        self.pinch_target: np.ndarray | None = None
        self.ik_errors: list[float] = []

    # ------------------------------------------------------------------ planning
    def _pinch_point(self, vertices: np.ndarray) -> np.ndarray:
        """Choose where to pinch: the highest garment point in the reachable part of the drum."""
        y_axis = scene.DRUM_AXIS_Y
        reachable = (
            (vertices[:, 0] > 0.46)
            & (vertices[:, 0] < 0.64)
            & (np.abs(vertices[:, 1] - y_axis) < 0.09)
        )
        if reachable.any():
            candidates = vertices[reachable]
            # The top of a fold (height above the drum's curved floor), near the drum's middle.
            lateral = candidates[:, 1] - y_axis
            floor = scene.DRUM_AXIS_Z - np.sqrt(scene.DRUM_RADIUS**2 - lateral**2)
            score = (candidates[:, 2] - floor) - 0.3 * np.abs(lateral)
            point = candidates[np.argmax(score)].copy()
        else:
            centroid = vertices.mean(axis=0)
            point = vertices[np.argmin(np.linalg.norm(vertices[:, :2] - centroid[:2], axis=1))]
            point = point.copy()
        point[0] = np.clip(point[0], 0.47, 0.63)
        point[1] = np.clip(point[1], y_axis - 0.08, y_axis + 0.08)
        # Close the fingertips below the top of the fold, just clear of the drum's floor.
        lateral = point[1] - y_axis
        floor = scene.DRUM_AXIS_Z - np.sqrt(scene.DRUM_RADIUS**2 - lateral**2)
        point[2] = max(floor + PINCH_FLOOR_CLEARANCE, point[2] - PINCH_DEPTH)
        return point

    def _keyframes(self, pinch: np.ndarray) -> list[_Keyframe]:
        rng = self._rng
        human = self.style == "human"
        jitter_xy = rng.uniform(-0.015, 0.015, size=2) if human else np.zeros(2)
        grasp_rot = _pitch(-0.5)
        # Fingers down and 30 degrees back (towards the robot), any yaw.
        carry_rot = np.array([np.sin(0.5), 0.0, np.cos(0.5)])
        # Fingers straight down to let go: a garment draped over a tilted finger stays on it.
        release_rot = np.array([0.0, 0.0, 1.0])
        door = (0.40, scene.DRUM_AXIS_Y, 0.80)
        door_out = (0.42, scene.DRUM_AXIS_Y, 0.84)
        door_out_rot = _pitch(-1.0)
        door_rot = _pitch(-0.8)
        clear_of_door = (0.26, scene.DRUM_AXIS_Y - 0.08, 0.86)
        bx, by, _ = getattr(self.env.unwrapped, "basket_centre", scene.BASKET_CENTRE)
        above_basket = (bx + jitter_xy[0], by - 0.03 + jitter_xy[1], 0.86)
        over_basket = (above_basket[0], above_basket[1], 0.52)
        return [
            _Keyframe(door, door_rot, GRIPPER_OPEN, 2.0),
            _Keyframe(
                (pinch[0] - 0.02, pinch[1], pinch[2] + 0.10),
                grasp_rot,
                GRIPPER_OPEN,
                1.8,
                delicate=True,
            ),
            _Keyframe(tuple(pinch), grasp_rot, GRIPPER_OPEN, 1.2, delicate=True),
            _Keyframe(None, None, GRIPPER_CLOSED, 0.8, hold_time=0.3),
            _Keyframe((pinch[0] - 0.03, pinch[1], pinch[2] + 0.17), grasp_rot, GRIPPER_CLOSED, 1.4),
            _Keyframe(door_out, door_out_rot, GRIPPER_CLOSED, 1.6),
            _Keyframe(clear_of_door, carry_rot, GRIPPER_CLOSED, 2.2),
            _Keyframe(above_basket, carry_rot, GRIPPER_CLOSED, 2.0, hold_time=0.5),
            _Keyframe(over_basket, release_rot, GRIPPER_CLOSED, 1.0, hold_time=0.4, delicate=True),
            _Keyframe(None, None, GRIPPER_RELEASE, 0.6, hold_time=0.3),
            # A twist of the wrist unhooks a garment that wrapped around a finger.
            _Keyframe(None, None, GRIPPER_RELEASE, 0.6, wrist_roll=0.9),
            _Keyframe(above_basket, release_rot, GRIPPER_RELEASE, 1.6),
            _Keyframe(clear_of_door, carry_rot, GRIPPER_OPEN, 1.4),
            _Keyframe(HOME, None, GRIPPER_OPEN, 1.6),
        ]

    def reset(self, seed: int | None = None) -> None:
        """Plan the episode from the environment's current (just reset) state.

        Parameters
        ----------
        seed : int, optional
            Re-seed the demonstrator's randomness, so that this episode's plan does not depend
            on earlier episodes. Without it the stream of draws continues.
        """
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        env = self.env
        vertices = env.garment_vertices()
        pinch = self._pinch_point(vertices)
        self.pinch_target = pinch
        human = self.style == "human"
        pace = (self._rng.uniform(0.85, 1.2) if human else 1.0) / self.speed
        q = env.measured_state()[0]
        gripper = GRIPPER_OPEN
        self.ik_errors: list[float] = []
        samples: list[np.ndarray] = []
        careful: list[bool] = []
        period = env.config.policy_period
        for frame in self._keyframes(pinch):
            if frame.position == HOME:
                target = HOME_POSTURE.copy()
            elif frame.position is None:
                target = q.copy()
                target[-1] += frame.wrist_roll
                np.clip(target, self.ik.lower, self.ik.upper, out=target)
            else:
                target, error = self.ik.solve(
                    np.asarray(frame.position), frame.rotation, q, posture=q
                )
                self.ik_errors.append(error)
            # Near the garment (delicate moves and gripper actions) an operator is careful.
            calm = frame.delicate or frame.position is None
            if human and frame.delicate:
                hesitation = self._rng.uniform(0.2, 0.7) / self.speed
                for _ in range(round(hesitation / period)):
                    samples.append(np.append(q, gripper))
                    careful.append(True)
            steps = max(1, round(frame.move_time * pace / period))
            for k in range(1, steps + 1):
                tau = k / steps
                blend = tau**3 * (10 - 15 * tau + 6 * tau**2)
                arm = q + (target - q) * blend
                grip = gripper + (frame.gripper - gripper) * blend
                samples.append(np.append(arm, grip))
                careful.append(calm)
            for _ in range(round(frame.hold_time * pace / period)):
                samples.append(np.append(target, frame.gripper))
                careful.append(True)
            q, gripper = target, frame.gripper
        plan = np.array(samples)
        if human:
            plan[:, :N_ARM_JOINTS] += self._tremor(len(plan)) * np.where(careful, 0.3, 1.0)[:, None]
        self._plan = plan
        self._index = 0

    def _tremor(self, n: int) -> np.ndarray:
        return hand_tremor(self._rng, n)

    # ------------------------------------------------------------------ policy API
    @property
    def done(self) -> bool:
        """Whether the plan has been played to its end."""
        return self._index >= len(self._plan)

    @property
    def plan(self) -> np.ndarray:
        """The planned 10 Hz targets, shape (T, 9) (a copy)."""
        return self._plan.copy()

    def act(self, observation=None) -> np.ndarray:
        """Return the next joint targets (9,) as float32; the observation is not used."""
        if len(self._plan) == 0:
            raise RuntimeError("call reset() after env.reset() before act()")
        row = self._plan[min(self._index, len(self._plan) - 1)]
        self._index += 1
        return row.astype(np.float32)

    def reference(self, observation=None, horizon: int = 1, *, advance: bool = False) -> np.ndarray:
        """Return the next ``horizon`` targets, shape (horizon, 9), float32.

        Row 0 is what :meth:`act` returns next; past the plan's end the last target repeats.
        This is the preview a :class:`~dpl_aug_env.wrappers.SpeedSmoothingWrapper` with
        ``preview=horizon`` takes as its action. ``advance=True`` also moves on by one step, as
        :meth:`act` does; by default the plan's position is unchanged.
        """
        if len(self._plan) == 0:
            raise RuntimeError("call reset() after env.reset() before reference()")
        if isinstance(horizon, bool) or not isinstance(horizon, int) or horizon < 1:
            raise ValueError(f"horizon must be an int >= 1, got {horizon!r}")
        rows = np.minimum(np.arange(self._index, self._index + horizon), len(self._plan) - 1)
        if advance:
            self._index += 1
        return self._plan[rows].astype(np.float32)

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        """Stable-baselines3-style alias of :meth:`act`: returns ``(action, state)``."""
        return self.act(observation), state
