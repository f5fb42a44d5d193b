"""The scripted demonstrator of ``GarmentPickPlace-v1``: collision-free, closed loop, paced.

It stands in for the paper's teleoperator, from the simulator's privileged state:

- **Paths** of the pinch point are straight lines between poses (into the drum through the
  middle of the door, down to the garment, out, over the basket), each solved by mink's
  differential inverse kinematics with a collision-avoidance limit between the arm and the
  washer and basket (:class:`~dpl_aug_env.envs.path_ik.CollisionFreeIK`).
- **Pace**: each line is timed by a minimum-jerk profile whose duration keeps the pinch point
  below a hand speed and every joint below a fraction of its velocity limit
  (:class:`DemonstratorPace`), then sampled every policy period (10 Hz).
- **Closed loop** on the garment's vertices: the pinch point is chosen on the garment as it
  lies; after the fingers close the demonstrator checks that both pads hold cloth, and after
  the garment is out of the drum that it is still held; otherwise it opens, picks a new pinch
  point from where the cloth now lies and tries again (at most ``max_attempts`` grasps). With
  :attr:`ExpertV1Params.lift_check` it also asks :meth:`ScriptedDemonstratorV1.lift_holds`
  once the garment is lifted inside the drum, and lays down and grasps again a garment that
  does not hold. After the release it checks that neither pad still touches the garment; a garment
  caught on a finger is laid on the basket's floor and shaken off with the wrist (at most
  ``MAX_UNHOOKS`` times).

``style="human"`` adds a person's hesitations before delicate moves and a slow jitter of the
targets; ``style="clean"`` moves without either. :class:`ExpertV1Params` holds the geometry of
the grasp (pinch depth, finger pitch and roll, lift height, ...); its defaults are the
demonstrator that records the demonstrations. The planned rows are what :meth:`act` and
:meth:`reference` return; a failed check replaces the rows not yet played.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields

import numpy as np

from dpl_aug_env.envs import scene
from dpl_aug_env.envs.expert import (
    GRIPPER_CLOSED,
    GRIPPER_OPEN,
    GRIPPER_RELEASE,
    STYLES,
    _pitch,
    hand_tremor,
)
from dpl_aug_env.envs.garment_pick_place import HOME_POSTURE, GarmentPickPlaceEnv
from dpl_aug_env.envs.path_ik import CollisionFreeIK, PoseTarget
from dpl_aug_env.robot import N_ARM_JOINTS, arm_limits

MINIMUM_JERK_PEAK = 1.875
"""Peak speed of a minimum-jerk move over its average speed (15/8)."""
DOWN = (0.0, 0.0, 1.0)
"""Site z axis pointing up: the fingers point straight down."""


@dataclass(frozen=True)
class DemonstratorPace:
    """How fast the demonstrator moves (at ``speed=1``).

    Attributes
    ----------
    hand_speed : float
        Peak speed of the pinch point on a free move [m/s].
    careful_hand_speed : float
        Peak speed near the garment and into the basket [m/s].
    carry_hand_speed : float
        Peak speed while carrying the garment from the door to the basket [m/s] (a pinched
        cloth swings, and slips, when carried faster).
    joint_speed_fraction : float
        Peak planned joint speed as a fraction of each joint's velocity limit.
    minimum_move_time : float
        Shortest duration of a move [s].
    gripper_time : float
        Duration of closing or opening the gripper [s].
    """

    hand_speed: float = 0.30
    careful_hand_speed: float = 0.15
    carry_hand_speed: float = 0.25
    joint_speed_fraction: float = 0.28
    minimum_move_time: float = 0.6
    gripper_time: float = 0.8

    def __post_init__(self) -> None:
        for name in ("hand_speed", "careful_hand_speed", "carry_hand_speed", "minimum_move_time",
                     "gripper_time"):  # fmt: skip
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value!r}")
        if not 0 < self.joint_speed_fraction <= 1:
            raise ValueError(
                f"joint_speed_fraction must be in (0, 1], got {self.joint_speed_fraction!r}"
            )


@dataclass(frozen=True)
class _Move:
    """One move of the plan: a line to ``target`` (or only the gripper when None)."""

    target: PoseTarget | None
    gripper: float
    careful: bool = False
    carry: bool = False
    hold_time: float = 0.0
    wrist_roll: float = 0.0
    clearance: float | None = None
    check: str | None = None


GRASP_ROTATION = _pitch(-0.5)
"""Fingers down and pointing 0.5 rad forward, into the drum."""
DOOR_ROTATION = _pitch(-0.7)
PINCH_CLEARANCE = 0.002
"""Clearance the fingertips keep from the drum's floor while closing in on the garment [m]."""
PINCH_DEPTH = 0.02
"""How far below the top of the chosen fold the pinch point goes [m]."""
OUTSIDE_DOOR = PoseTarget((0.33, scene.DRUM_AXIS_Y - 0.02, 0.79), rotation=_pitch(-0.8))
"""In front of the door's middle, fingers pointing in."""
REACHABLE_X = (0.43, 0.59)
"""Part of the drum floor along x where the hand reaches the floor with room to pinch [m]."""
HELD_OPENING = 0.003
"""Smallest gripper opening [m] of closed fingers that hold cloth between them."""
TRIED_RADIUS = 0.03
"""A retry pinches at least this far from the points tried before [m] (where the cloth allows)."""
REACHABLE_LATERAL = 0.09
"""Largest sideways distance from the drum's axis of a pinch point [m]."""
RELEASE_HEIGHT = 0.60
"""Height of the pinch point when the garment is let go over the basket [m] (floor: 0.39)."""
UNHOOK_HEIGHT = 0.50
"""Height of the pinch point while shaking off a garment caught on a finger [m]."""
SETTLE_TIME = 0.5
"""Wait [s] after laying down a garment held by the pads' tips, before choosing a new pinch."""
MAX_UNHOOKS = 2
"""Times the demonstrator shakes off a garment still caught on a finger after the release."""
RELEASE_ORIENTATION_COST = 0.02
"""Orientation weight over the basket: the hand tilts to reach a basket far from the shoulder."""


LOWEST_PINCH = 0.006
"""Lowest pinch point above the drum's floor [m] (a lying layer's vertices sit 6.5 mm high)."""
LIFT_HEIGHT = 0.14
"""How high above the pinch point the garment is lifted inside the drum [m]."""
GRASP_PITCH = 0.5
"""How far the fingers point forward, into the drum, at the garment [rad]."""


def _yaw(angle: float) -> np.ndarray:
    """Rotation matrix (3, 3) of ``angle`` [rad] about the pinch site's z axis (the fingers)."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class ExpertV1Params:
    """The geometry of the v1 demonstrator's grasp; the defaults record the demonstrations.

    A study varies the grasp by passing other values to :class:`ScriptedDemonstratorV1`
    (``params=``); the plan is read from :attr:`ScriptedDemonstratorV1.params` each time a grasp
    is planned, so a subclass may replace it between grasps (e.g. in :meth:`pinch_point`).

    Attributes
    ----------
    pinch_depth : float
        How far below the top of the chosen fold the pinch point goes [m], in [0, 0.05].
    lowest_pinch : float
        Lowest pinch point above the drum's floor under it [m], in [0, 0.03].
    grasp_pitch : float
        How far the fingers point forward (into the drum) at the garment, on the way down to it
        and on the lift [rad], in [0, 1]; 0 points them straight down.
    grasp_roll : float
        Turn of the hand about the fingers at the garment [rad], in [-pi/2, pi/2]: it turns the
        axis along which the fingers close in the horizontal plane.
    squeeze_depth : float
        How far the hand moves down while the fingers close [m], in [0, 0.02]; 0: the hand
        stays put while they close.
    lift_height : float
        How high above the pinch point the garment is lifted inside the drum, before it is
        carried out through the door [m], in [0.05, 0.25].
    carry_roll : float
        Turn of the hand about the fingers out of the door and up over its rim [rad], in
        [-pi/2, pi/2]: a turn tilts the closing axis, so the lower pad bears more of the
        garment's weight.
    lift_check : bool
        Whether, once the garment is lifted inside the drum, the demonstrator asks
        :meth:`ScriptedDemonstratorV1.lift_holds` and, if not, lays the garment down where it
        pinched it, lets go, backs off, waits :data:`SETTLE_TIME` and grasps again (one of the
        ``max_attempts`` grasps). False: no check at the lift (the carry check outside the drum
        still runs).
    """

    pinch_depth: float = PINCH_DEPTH
    lowest_pinch: float = LOWEST_PINCH
    grasp_pitch: float = GRASP_PITCH
    grasp_roll: float = 0.0
    squeeze_depth: float = 0.0
    lift_height: float = LIFT_HEIGHT
    carry_roll: float = 0.0
    lift_check: bool = False

    def __post_init__(self) -> None:
        half_turn = math.pi / 2
        ranges = {
            "pinch_depth": (0.0, 0.05),
            "lowest_pinch": (0.0, 0.03),
            "grasp_pitch": (0.0, 1.0),
            "grasp_roll": (-half_turn, half_turn),
            "squeeze_depth": (0.0, 0.02),
            "lift_height": (0.05, 0.25),
            "carry_roll": (-half_turn, half_turn),
        }
        for field in fields(self):
            value = getattr(self, field.name)
            if field.name == "lift_check":
                if not isinstance(value, bool):
                    raise ValueError(f"lift_check must be True or False, got {value!r}")
                continue
            low, high = ranges[field.name]
            number = isinstance(value, int | float) and not isinstance(value, bool)
            if not (number and low <= value <= high):
                raise ValueError(
                    f"{field.name} must be a number in [{low:g}, {high:g}], got {value!r}"
                )

    @property
    def grasp_rotation(self) -> np.ndarray:
        """Orientation (3, 3) of the pinch site above, at and lifted from the garment."""
        rotation = _pitch(-self.grasp_pitch)
        return rotation @ _yaw(self.grasp_roll) if self.grasp_roll else rotation


def choose_pinch_point(
    vertices: np.ndarray,
    tried: Sequence[np.ndarray] = (),
    depth: float = PINCH_DEPTH,
    lowest: float = LOWEST_PINCH,
) -> np.ndarray:
    """Choose where to pinch a garment: ``depth`` below the top of its highest fold [m].

    Parameters
    ----------
    vertices : numpy.ndarray
        The garment's vertex positions (n, 3) [m] (``env.garment_vertices()``).
    tried : sequence of numpy.ndarray
        Pinch points (3,) [m] tried before in the episode: points within
        :data:`TRIED_RADIUS` of them score lower.
    depth : float
        How far below the top of the fold the pinch point goes [m].
    lowest : float
        Lowest pinch point above the drum's floor under it [m].

    Returns
    -------
    numpy.ndarray
        The pinch point (3,) [m], in the reachable part of the drum, at least ``lowest`` above
        its floor.
    """
    axis_y = scene.DRUM_AXIS_Y
    floor = scene.drum_floor_height
    reachable = (
        (vertices[:, 0] > REACHABLE_X[0])
        & (vertices[:, 0] < REACHABLE_X[1])
        & (np.abs(vertices[:, 1] - axis_y) < REACHABLE_LATERAL)
    )
    candidates = vertices[reachable] if reachable.any() else vertices
    height = candidates[:, 2] - floor(candidates[:, 1])
    centroid = vertices.mean(axis=0)
    score = height - 0.3 * np.abs(candidates[:, 1] - axis_y)
    score -= 0.1 * np.linalg.norm(candidates[:, :2] - centroid[:2], axis=1)
    for point in tried:  # a point that slipped once is likely to slip again
        near = np.linalg.norm(candidates[:, :2] - point[:2], axis=1) < TRIED_RADIUS
        score[near] -= 1.0
    point = candidates[np.argmax(score)].copy()
    point[0] = np.clip(point[0], *REACHABLE_X)
    point[1] = np.clip(point[1], axis_y - REACHABLE_LATERAL, axis_y + REACHABLE_LATERAL)
    point[2] = max(float(floor(point[1])) + lowest, point[2] - depth)
    return point


class ScriptedDemonstratorV1:
    """A policy that solves ``GarmentPickPlace-v1`` from the simulator's privileged state.

    Parameters
    ----------
    env : gymnasium.Env
        The environment (any wrapper around a :class:`GarmentPickPlaceEnv`).
    style : {"human", "clean"}
        ``human``: hesitations and jitter; ``clean``: neither.
    seed : int, optional
        Seed of the demonstrator's own randomness (hesitations, jitter, pace).
    speed : float
        Divides every duration; 1 is the person's pace.
    pace : DemonstratorPace, optional
        Hand and joint speeds at ``speed=1``.
    max_attempts : int
        Grasps tried before the demonstrator gives up and returns home.
    params : ExpertV1Params, optional
        The geometry of the grasp (the defaults: the demonstrator of the demonstrations).

    Notes
    -----
    Call :meth:`reset` after each ``env.reset``; :meth:`act` then returns one 9-vector of
    joint targets (8 arm joints [rad], gripper opening [m]) per policy step.
    """

    def __init__(
        self,
        env,
        style: str = "human",
        seed: int | None = None,
        speed: float = 1.0,
        pace: DemonstratorPace | None = None,
        max_attempts: int = 5,
        params: ExpertV1Params | None = None,
    ) -> None:
        if style not in STYLES:
            raise ValueError(f"style must be one of {STYLES}, got {style!r}")
        if not (np.isfinite(speed) and speed > 0):
            raise ValueError(f"speed must be a positive number, got {speed!r}")
        if isinstance(max_attempts, bool) or not isinstance(max_attempts, int) or max_attempts < 1:
            raise ValueError(f"max_attempts must be an int >= 1, got {max_attempts!r}")
        if params is not None and not isinstance(params, ExpertV1Params):
            raise ValueError(f"params must be an ExpertV1Params, got {type(params).__name__}")
        base = env.unwrapped
        if not isinstance(base, GarmentPickPlaceEnv):
            raise ValueError(
                f"ScriptedDemonstratorV1 needs a GarmentPickPlaceEnv, got {type(base).__name__}"
            )
        self.env = base
        self.style = style
        self.speed = float(speed)
        self.pace = pace or DemonstratorPace()
        self.max_attempts = max_attempts
        self.params = params or ExpertV1Params()
        self.ik = CollisionFreeIK()
        self._velocity_limit = arm_limits().velocity_max
        self._rng = np.random.default_rng(seed)
        self._plan = np.empty((0, N_ARM_JOINTS + 1))
        self._checks: dict[int, str] = {}
        self._index = 0
        self._pace_factor = 1.0
        self.attempts = 0
        self.unhooks = 0
        self._tried: list[np.ndarray] = []
        self.pinch_target: np.ndarray | None = None
        self.ik_errors: list[float] = []
        self.events: list[tuple[int, str]] = []
        self._steps = 0

    # ------------------------------------------------------------------ choosing
    def pinch_point(self, vertices: np.ndarray) -> np.ndarray:
        """Choose where to pinch (:func:`choose_pinch_point`, away from the points tried).

        Parameters
        ----------
        vertices : numpy.ndarray
            The garment's vertex positions (n, 3) [m].

        Returns
        -------
        numpy.ndarray
            The pinch point (3,) [m], with :attr:`params`' depth and lowest height.
        """
        params = self.params
        return choose_pinch_point(vertices, self._tried, params.pinch_depth, params.lowest_pinch)

    def lift_holds(self) -> bool:
        """Whether the garment just lifted inside the drum is held well enough to carry out.

        Asked once per grasp when :attr:`ExpertV1Params.lift_check` is set, from the
        simulator's state: both pads touch the garment and the fingers stay apart (cloth
        between them, :data:`HELD_OPENING`), as the grasp check asks. A subclass may ask more
        (e.g. where the cloth sits on the pads, :meth:`GarmentPickPlaceEnv.garment_hold_heights`).
        When it returns False the demonstrator lays the garment down where it pinched it, lets
        go, backs off, waits :data:`SETTLE_TIME` and grasps again.

        Returns
        -------
        bool
            True to carry the garment on.
        """
        env = self.env
        return all(env.garment_contacts()) and env.gripper_opening > HELD_OPENING

    def _moves(self, pinch: np.ndarray, from_outside: bool) -> list[_Move]:
        """List the moves from the current pose to the garment, out and into the basket."""
        human = self.style == "human"
        params = self.params
        hold = "hold" if params.lift_check else None
        jitter = self._rng.uniform(-0.01, 0.01, size=2) if human else np.zeros(2)
        axis_y = scene.DRUM_AXIS_Y
        outside = OUTSIDE_DOOR
        inside = PoseTarget((0.47, 0.5 * (axis_y + pinch[1]), 0.72), rotation=DOOR_ROTATION)
        grasp = params.grasp_rotation
        above = PoseTarget((pinch[0] - 0.02, pinch[1], pinch[2] + 0.08), rotation=grasp)
        at = PoseTarget(tuple(pinch), rotation=grasp)
        lifted = PoseTarget((pinch[0] - 0.03, pinch[1], pinch[2] + params.lift_height),
                            rotation=grasp)  # fmt: skip
        out_inside = PoseTarget((0.47, axis_y, 0.74), rotation=DOOR_ROTATION)
        carry = _pitch(-0.9)
        if params.carry_roll:
            carry = carry @ _yaw(params.carry_roll)
        out = PoseTarget((0.32, axis_y - 0.04, 0.80), rotation=carry)
        bx, by, _ = self.env.basket_centre
        # The cloth trails behind the hand, towards the washer: let go past the basket's middle.
        over = (bx - 0.03 + jitter[0], by - 0.04 + jitter[1])
        tilt = RELEASE_ORIENTATION_COST
        clear_of_rim = PoseTarget((0.29, axis_y - 0.06, 0.88), rotation=carry,
                                  orientation_cost=0.05)  # fmt: skip
        above_basket = PoseTarget((*over, 0.74), axis=DOWN, orientation_cost=tilt)
        in_basket = PoseTarget((*over, RELEASE_HEIGHT), axis=DOWN, orientation_cost=tilt)
        close = _Move(None, GRIPPER_CLOSED, hold_time=0.3, check="grasp")
        if params.squeeze_depth:  # down while the fingers close
            low = PoseTarget((pinch[0], pinch[1], pinch[2] - params.squeeze_depth), rotation=grasp)
            close = _Move(low, GRIPPER_CLOSED, careful=True, hold_time=0.3,
                          clearance=PINCH_CLEARANCE, check="grasp")  # fmt: skip
        moves = [] if from_outside else [_Move(outside, GRIPPER_OPEN)]
        moves += [
            _Move(inside, GRIPPER_OPEN),
            _Move(above, GRIPPER_OPEN, careful=True),
            _Move(at, GRIPPER_OPEN, careful=True, clearance=PINCH_CLEARANCE),
            close,
            _Move(lifted, GRIPPER_CLOSED, carry=True, clearance=PINCH_CLEARANCE, check=hold),
            _Move(out_inside, GRIPPER_CLOSED),
            _Move(out, GRIPPER_CLOSED, check="carry"),
            # Up before across: the cloth still on the drum's floor is pulled up over the door's
            # lower rim instead of dragged along it.
            _Move(clear_of_rim, GRIPPER_CLOSED, careful=True),
            _Move(above_basket, GRIPPER_CLOSED, carry=True, hold_time=0.4),
            _Move(in_basket, GRIPPER_CLOSED, careful=True, hold_time=0.3),
            _Move(None, GRIPPER_RELEASE, hold_time=0.3),
            # A twist of the wrist unhooks a garment that wrapped around a finger.
            _Move(None, GRIPPER_RELEASE, wrist_roll=0.9, check="release"),
            _Move(above_basket, GRIPPER_RELEASE),
        ]
        return moves

    # ------------------------------------------------------------------ timing
    def _duration(
        self, path: np.ndarray, length: float, careful: bool, carry: bool = False
    ) -> float:
        """Duration [s] of a minimum-jerk move along ``path`` (n, 8) of hand length [m]."""
        pace = self.pace
        hand = pace.careful_hand_speed if careful else pace.hand_speed
        if carry:
            hand = min(hand, pace.carry_hand_speed)
        hand_time = MINIMUM_JERK_PEAK * length / hand
        rate = np.abs(np.diff(path, axis=0)).max(axis=0) * (len(path) - 1)
        joint_time = MINIMUM_JERK_PEAK * float(
            np.max(rate / (pace.joint_speed_fraction * self._velocity_limit))
        )
        return max(pace.minimum_move_time, hand_time, joint_time) * self._pace_factor / self.speed

    def _sample(self, path: np.ndarray, duration: float) -> np.ndarray:
        """Rows of ``path`` (n, 8) at every policy period of a minimum-jerk move."""
        period = self.env.config.policy_period
        steps = max(1, round(duration / period))
        tau = np.arange(1, steps + 1) / steps
        progress = tau**3 * (10 - 15 * tau + 6 * tau**2) * (len(path) - 1)
        grid = np.arange(len(path))
        return np.column_stack([np.interp(progress, grid, path[:, j]) for j in range(N_ARM_JOINTS)])

    # ------------------------------------------------------------------ planning
    def _plan_from(self, q: np.ndarray, gripper: float, moves: list[_Move]) -> None:
        """Turn ``moves`` into 10 Hz rows from the pose ``q`` (8,) with ``gripper`` [m]."""
        human = self.style == "human"
        period = self.env.config.policy_period
        rows: list[np.ndarray] = []
        calm: list[bool] = []
        checks: dict[int, str] = {}
        for move in moves:
            if human and move.careful:
                for _ in range(round(self._rng.uniform(0.2, 0.7) / self.speed / period)):
                    rows.append(np.append(q, gripper))
                    calm.append(True)
            if move.target is None:
                target = q.copy()
                target[-1] = np.clip(target[-1] + move.wrist_roll, self.ik.lower[-1],
                                     self.ik.upper[-1])  # fmt: skip
                path = np.vstack([q, target])
                duration = max(self.pace.gripper_time, self.pace.minimum_move_time)
                duration = max(duration * self._pace_factor / self.speed,
                               self._duration(path, 0.0, True))  # fmt: skip
            else:
                start_pos, _ = self.ik.pose(q)
                path, error = self.ik.line(q, move.target, q, gripper, move.clearance)
                self.ik_errors.append(error)
                length = float(np.linalg.norm(np.asarray(move.target.position) - start_pos))
                duration = self._duration(path, length, move.careful, move.carry)
            arm = self._sample(path, duration)
            steps = len(arm)
            tau = np.arange(1, steps + 1) / steps
            blend = tau**3 * (10 - 15 * tau + 6 * tau**2)
            grip = gripper + (move.gripper - gripper) * blend
            rows.extend(np.column_stack([arm, grip]))
            calm.extend([move.careful or move.target is None] * steps)
            q, gripper = path[-1].copy(), move.gripper
            for _ in range(round(move.hold_time * self._pace_factor / self.speed / period)):
                rows.append(np.append(q, gripper))
                calm.append(True)
            if move.check:
                checks[len(rows)] = move.check
        plan = np.array(rows)
        if human:
            plan[:, :N_ARM_JOINTS] += self._tremor(len(plan)) * np.where(calm, 0.3, 1.0)[:, None]
        self._plan = plan
        self._checks = checks
        self._index = 0

    def _tremor(self, n: int) -> np.ndarray:
        return hand_tremor(self._rng, n)

    def _plan_grasp(self, q: np.ndarray, gripper: float, from_outside: bool) -> None:
        self.attempts += 1
        pinch = self.pinch_point(self.env.garment_vertices())
        self.pinch_target = pinch
        self._tried.append(pinch)
        self._plan_from(q, gripper, self._moves(pinch, from_outside))

    def _plan_retry(
        self, q: np.ndarray, gripper: float, inside: bool, backed_off: bool = False
    ) -> None:
        """Open, back off and grasp again from where the garment lies now (or give up).

        ``backed_off``: the hand is already open above the cloth inside the drum; go straight
        to above the new pinch point.
        """
        if self.attempts >= self.max_attempts:
            self.events.append((self._steps, "give up"))
            self._plan_home(q, gripper)
            return
        self.attempts += 1
        pinch = self.pinch_point(self.env.garment_vertices())
        self.pinch_target = pinch
        self._tried.append(pinch)
        moves = self._moves(pinch, from_outside=True)
        if backed_off:
            moves = moves[1:]
        elif inside:
            position, _ = self.ik.pose(q)
            back = PoseTarget((position[0] - 0.02, position[1], position[2] + 0.07),
                              rotation=GRASP_ROTATION)  # fmt: skip
            # Let go, back off the cloth, then on to above the new pinch point.
            moves = [
                _Move(None, GRIPPER_OPEN),
                _Move(back, GRIPPER_OPEN, careful=True, clearance=PINCH_CLEARANCE),
                *moves[1:],
            ]
        self._plan_from(q, gripper, moves)

    def _plan_put_down(self, q: np.ndarray, gripper: float) -> None:
        """Lay a garment held by the pads' tips back where it was pinched, let go, back off.

        The next pinch point is chosen once the cloth has settled (the ``settled`` step), not
        while it still hangs from the fingers.
        """
        pinch = self.pinch_target if self.pinch_target is not None else self.ik.pose(q)[0]
        down = PoseTarget((pinch[0], pinch[1], pinch[2] + 0.01), rotation=GRASP_ROTATION)
        back = PoseTarget((pinch[0] - 0.02, pinch[1], pinch[2] + 0.08), rotation=GRASP_ROTATION)
        moves = [
            _Move(down, GRIPPER_CLOSED, careful=True, clearance=PINCH_CLEARANCE),
            _Move(None, GRIPPER_OPEN),
            _Move(
                back,
                GRIPPER_OPEN,
                careful=True,
                clearance=PINCH_CLEARANCE,
                hold_time=SETTLE_TIME,
                check="settled",
            ),
        ]
        self._plan_from(q, gripper, moves)

    def _plan_unhook(self, q: np.ndarray, gripper: float) -> None:
        """Shake off a garment still on a finger after the release, from the pose ``q`` (8,)."""
        self.unhooks += 1
        position, _ = self.ik.pose(q)
        low = PoseTarget((position[0], position[1], UNHOOK_HEIGHT), axis=DOWN,
                         orientation_cost=RELEASE_ORIENTATION_COST)  # fmt: skip
        high = PoseTarget((position[0], position[1], position[2] + 0.14), axis=DOWN,
                          orientation_cost=RELEASE_ORIENTATION_COST)  # fmt: skip
        last = self.unhooks >= MAX_UNHOOKS
        moves = [
            # Down until the cloth lies on the basket's floor, then the wrist back and forth.
            _Move(low, GRIPPER_RELEASE, careful=True, hold_time=0.3),
            _Move(None, GRIPPER_RELEASE, wrist_roll=-1.8),
            _Move(None, GRIPPER_RELEASE, wrist_roll=1.8, check=None if last else "release"),
            _Move(high, GRIPPER_RELEASE, careful=True),
        ]
        self._plan_from(q, gripper, moves)

    def _plan_home(self, q: np.ndarray, gripper: float) -> None:
        """Let go and return home, out of the drum through the door first if inside it."""
        position, _ = self.ik.pose(q)
        moves = [_Move(None, GRIPPER_OPEN)]
        if position[0] > scene.DRUM_X_RANGE[0] - 0.05:
            back = PoseTarget(
                (position[0] - 0.02, position[1], position[2] + 0.07), rotation=GRASP_ROTATION
            )
            door = PoseTarget((0.47, scene.DRUM_AXIS_Y, 0.74), rotation=DOOR_ROTATION)
            moves += [
                _Move(back, GRIPPER_OPEN, careful=True, clearance=PINCH_CLEARANCE),
                _Move(door, GRIPPER_OPEN),
                _Move(OUTSIDE_DOOR, GRIPPER_OPEN),
            ]
        self._plan_from(q, gripper, moves)
        last = self._plan[-1, :N_ARM_JOINTS]
        path = np.vstack([last, HOME_POSTURE])
        arm = self._sample(path, self._duration(path, 0.0, False))
        home = np.column_stack([arm, np.full(len(arm), GRIPPER_OPEN)])
        self._plan = np.vstack([self._plan, home])
        self._checks = {}

    def reset(self, seed: int | None = None) -> None:
        """Plan the episode from the environment's current (just reset) state.

        Parameters
        ----------
        seed : int, optional
            Re-seed the demonstrator's randomness; without it the stream of draws continues.
        """
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        self.ik.sync(self.env.model)
        human = self.style == "human"
        self._pace_factor = self._rng.uniform(0.9, 1.15) if human else 1.0
        self.attempts = 0
        self.unhooks = 0
        self._tried = []
        self.ik_errors = []
        self.events = []
        self._steps = 0
        q = self.env.measured_state()[0]
        self._plan_grasp(q, GRIPPER_OPEN, from_outside=False)

    def take_over(self, step: int | None = None) -> str:
        """Plan the rest of the episode from the simulator's state now, whoever moved the arm.

        Another policy (a learned one) may play the first steps of an episode; the demonstrator
        then goes on from the setpoint that policy last sent and from where the garment lies:

        - the garment held between the pads: carry it out of the drum (through the door's
          middle when the hand is inside it) and into the basket, with the usual checks;
        - otherwise: open, back off the cloth if the hand is in the drum, and grasp again from
          where the garment lies now, with a fresh count of ``max_attempts`` grasps.

        Call :meth:`reset` after ``env.reset`` as usual (it syncs the inverse kinematics with
        the model); :meth:`act` and :meth:`reference` then play the new plan.

        Parameters
        ----------
        step : int, optional
            Policy steps of the episode so far: the demonstrator's step count (:attr:`events`)
            goes on from there.

        Returns
        -------
        str
            ``"carry"`` or ``"grasp"``: what the new plan starts with (also in :attr:`events`).
        """
        env = self.env
        if step is not None:
            self._steps = int(step)
        q, _ = env.setpoint
        gripper = float(env.gripper_target)
        position, _ = self.ik.pose(q)
        inside = bool(position[0] > scene.DRUM_X_RANGE[0] - 0.05)
        held = all(env.garment_contacts()) and env.gripper_opening > HELD_OPENING
        self.attempts = 0
        self.unhooks = 0
        self._tried = []
        if held:
            self.pinch_target = self.env.gripper_position()
            moves = self._moves(self.pinch_target, from_outside=True)
            # From the door's middle (inside the drum) or from the way out (outside it) on.
            first = next(i for i, m in enumerate(moves) if m.check == "carry") - int(inside)
            self._plan_from(q, gripper, moves[first:])
            self.attempts = 1
        elif inside:
            self._plan_retry(q, gripper, inside=True)
        else:
            self._plan_grasp(q, gripper, from_outside=False)
        what = "carry" if held else "grasp"
        self.events.append((self._steps, f"take over: {what}"))
        return what

    # ------------------------------------------------------------------ checks
    def _check(self, name: str) -> None:
        """Run a due check on the simulator's state; re-plan the rest if it fails."""
        env = self.env
        # Re-plan from the last row sent (checks come after at least one move).
        q = self._plan[self._index - 1, :N_ARM_JOINTS].copy()
        gripper = float(self._plan[self._index - 1, -1])
        if name == "settled":  # the cloth lies where it was put down: choose the next pinch
            self._plan_retry(q, gripper, inside=True, backed_off=True)
            return
        contacts = env.garment_contacts()
        if name == "release":
            passed = not any(contacts)
        else:
            passed = all(contacts)
        if name == "grasp":
            # Both pads on cloth is not enough: closed on nothing, their outer faces touch the
            # garment too. Cloth between them keeps the fingers apart (while they close on it;
            # carried, a pinch squeezes thinner).
            passed = passed and env.gripper_opening > HELD_OPENING
        if name == "hold":
            passed = self.lift_holds()
        if passed:
            return
        self.events.append((self._steps, f"{name} failed"))
        if name == "release":
            self._plan_unhook(q, gripper)
        elif name == "hold":
            self._plan_put_down(q, gripper)
        else:
            self._plan_retry(q, gripper, inside=(name == "grasp"))

    # ------------------------------------------------------------------ policy API
    @property
    def done(self) -> bool:
        """Whether the plan has been played to its end."""
        return self._index >= len(self._plan)

    @property
    def plan(self) -> np.ndarray:
        """The rows still planned from the last re-plan on, shape (T, 9) (a copy)."""
        return self._plan.copy()

    def _next_row(self) -> np.ndarray:
        if len(self._plan) == 0:
            raise RuntimeError("call reset() after env.reset() before act()")
        check = self._checks.pop(self._index, None)
        if check is not None:
            self._check(check)
        row = self._plan[min(self._index, len(self._plan) - 1)]
        self._index += 1
        self._steps += 1
        return row

    def act(self, observation=None) -> np.ndarray:
        """Return the next joint targets (9,) as float32.

        The observation is not used: the demonstrator reads the simulator's state.
        """
        return self._next_row().astype(np.float32)

    def reference(self, observation=None, horizon: int = 1, *, advance: bool = False) -> np.ndarray:
        """Return the next ``horizon`` planned targets, shape (horizon, 9), float32.

        Row 0 is what :meth:`act` returns next; past the plan's end the last row repeats. With
        ``advance=True`` the demonstrator also moves on by one step as :meth:`act` does (and
        runs a due check first, which may re-plan).
        """
        if len(self._plan) == 0:
            raise RuntimeError("call reset() after env.reset() before reference()")
        if isinstance(horizon, bool) or not isinstance(horizon, int) or horizon < 1:
            raise ValueError(f"horizon must be an int >= 1, got {horizon!r}")
        if advance:
            check = self._checks.pop(self._index, None)
            if check is not None:
                self._check(check)
        rows = np.minimum(np.arange(self._index, self._index + horizon), len(self._plan) - 1)
        preview = self._plan[rows].astype(np.float32)
        if advance:
            self._index += 1
            self._steps += 1
        return preview

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        """Stable-baselines3-style alias of :meth:`act`: returns ``(action, state)``."""
        return self.act(observation), state
