"""Settings of a continual-learning run: :class:`ContinualConfig` and the choices it takes.

:data:`DATA_MODES` (what a round fine-tunes on), :data:`REJECT_MODES` (what follows a round that
is not kept), :data:`EPISODE_METRICS` (the motion metrics a round row keeps per episode) and
:data:`ROUND_KEYS` (the keys every round row carries).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

from dpl_aug_env.playback import MPC_PREVIEW
from dpl_aug_env.validation import check_positive_int, check_speed

DATA_MODES = ("new", "all")
"""What a round fine-tunes on: ``new`` (the round's augmented episodes only) or ``all`` (the
demonstrations and every round's augmented episodes so far)."""

EPISODE_METRICS = ("mean_abs_vel", "mean_abs_acc", "mean_abs_jerk")
"""Per-episode motion metrics a round row keeps (for the paired comparisons)."""

REJECT_MODES = ("slower", "stop")
"""What follows a round whose success fell too far: retry slower, or stop."""

ROUND_KEYS = (
    "round",
    "success_rate",
    "mean_task_time_s",
    "speedup_vs_demos",
    "mean_abs_vel",
    "mean_abs_acc",
    "mean_abs_jerk",
)
"""Keys every row of ``rounds`` carries (more follow: collection and training figures)."""


@dataclass(frozen=True)
class ContinualConfig:
    """Settings of a continual-learning run.

    Attributes
    ----------
    rounds : int
        Rounds of augment, fine-tune, evaluate (>= 1).
    speed : float
        Speed multiplier of each round's augmentation run (the wrapper's range, [0.25, 8]).
    smoother : str
        Smoother of the augmentation run (a :func:`dpl_aug_env.smoothing.list_smoothers` name).
    preview : int
        Waypoints the policy predicts per step for the smoother (the MPC's reference; default
        :data:`~dpl_aug_env.playback.MPC_PREVIEW`).
    smoother_options : dict
        Keyword options of the smoother (e.g. ``{"solver": "osqp"}`` for ``mpc``; JSON-ready).
    episodes : int
        Augmented episodes kept per round.
    keep : str
        ``"success"`` (keep successful episodes only, the method) or ``"all"``.
    collect_seed : int
        Seed of round 1's first rollout; round r starts at ``collect_seed + 1000 (r - 1)``.
    max_attempts : int or None
        Rollouts per round at most (default ``3 * episodes``).
    data : str
        One of :data:`DATA_MODES`.
    epochs : int
        Fine-tuning epochs per round (at most; see ``train_minutes``); the learning rate falls
        along a cosine from ``lr`` to ``lr_final`` over them. The default fits v1's rounds in
        the budget: a fine-tune the budget stops while its learning rate is still high ends
        on noisy weights (batch size 1), and the loop says so.
    lr, lr_final : float
        Fine-tuning learning rate, decayed along a cosine to ``lr_final``.
    train_minutes : float or None
        Wall-time budget of one fine-tune [min]; it stops after the epoch that exceeds it.
    val_fraction : float
        Share of each dataset's episodes held out during fine-tuning, in [0, 1).
    threads : int or None
        Torch threads for fine-tuning (None: the CPUs available, at most 4).
    seed : int
        Seed of the splits, the fine-tunes' shuffling and augmentation.
    eval_episodes : int
        Evaluation episodes per round (seeds ``eval_seed ..``).
    eval_seed : int
        First evaluation seed.
    compare_sped_up : bool
        Also run the starting policy at ``speed`` x with linear interpolation on the
        evaluation seeds.
    max_steps : int or None
        Policy steps per episode at most, in collection and evaluation (None: the env's limit).
    max_success_drop : float or None
        A round whose native success is lower than round 0's by more than this (a fraction:
        0.05 is 5 points) is not kept; None keeps every round.
    on_reject : str
        What follows a round that is not kept: ``"slower"`` (the next round starts again from
        the last kept checkpoint at a speed halfway to 1x) or ``"stop"``.
    min_speed : float
        The loop stops instead of retrying a round slower than this (> 1; the first round
        runs at ``speed`` whatever it is).
    governor : dict or None
        Per-segment time scaling of the augmentation runs: the
        :class:`~dpl_aug_env.wrappers.SpeedGovernor` settings (``velocity_fraction``,
        ``min_speed``, ``gripper_speed``, ...) with the round's speed as its ``max_speed``; each
        step then runs as fast as that allows. A round's pace is then what its kept rollouts
        ran at (``achieved_speed``, the mean of their ``mean_speed``), not its top speed.
        None: every step at the round's speed.
    baseline : bool
        Once the rounds are done, for every kept round (the last first), also fine-tune the
        *starting* checkpoint on the demonstrations
        downsampled by the round's target speed-up (the product of the kept rounds' speeds:
        :func:`dpl_aug_env.data.downsample.downsample`) by the same recipe, with as many
        optimizer updates as the round's fine-tune (its learning rate annealing over its own
        epochs), and evaluate it natively on the same seeds: the simpler alternative to MPC
        augmentation.
    baseline_rounds : tuple of int or None
        With ``baseline``, the rounds paired with a baseline (each <= ``rounds``; a round of
        them that is not kept gets none, and the loop says so); None: every kept round.
    conv_precision : str or None
        The fine-tunes' convolution arithmetic (one of
        :data:`~dpl_aug_env.policies.sarnn.CONV_PRECISIONS`); None: the starting checkpoint's
        own, except ``bfloat16`` on a CPU without native bf16 kernels, where ``float32`` runs
        several times faster (:func:`~dpl_aug_env.policies.sarnn.native_bfloat16`). Each
        round's ``training`` records the one it used.
    """

    rounds: int = 2
    speed: float = 2.0
    smoother: str = "mpc"
    preview: int = MPC_PREVIEW
    smoother_options: dict[str, Any] = field(default_factory=dict)
    episodes: int = 20
    keep: str = "success"
    collect_seed: int = 2000
    max_attempts: int | None = None
    data: str = "new"
    epochs: int = 12
    lr: float = 1e-3
    lr_final: float = 1e-4
    train_minutes: float | None = 20.0
    val_fraction: float = 0.2
    threads: int | None = None
    seed: int = 0
    eval_episodes: int = 50
    eval_seed: int = 0
    compare_sped_up: bool = True
    max_steps: int | None = None
    max_success_drop: float | None = 0.05
    on_reject: str = "slower"
    min_speed: float = 1.1
    governor: dict[str, Any] | None = None
    baseline: bool = False
    baseline_rounds: tuple[int, ...] | None = None
    conv_precision: str | None = None

    def __post_init__(self) -> None:
        from dpl_aug_env.policies.sarnn import CONV_PRECISIONS
        from dpl_aug_env.smoothing import list_smoothers

        if self.conv_precision is not None and self.conv_precision not in CONV_PRECISIONS:
            raise ValueError(
                f"conv_precision must be None or one of {CONV_PRECISIONS}, got "
                f"{self.conv_precision!r}"
            )

        for name in ("rounds", "preview", "episodes", "epochs", "eval_episodes"):
            check_positive_int(getattr(self, name), name)
        check_speed(self.speed)
        if self.smoother not in list_smoothers():
            raise ValueError(
                f"unknown smoother {self.smoother!r}; available: {', '.join(list_smoothers())}"
            )
        if not isinstance(self.smoother_options, dict):
            raise ValueError(
                f"smoother_options must be a dict, got {type(self.smoother_options).__name__}"
            )
        object.__setattr__(self, "smoother_options", dict(self.smoother_options))
        if self.data not in DATA_MODES:
            raise ValueError(f"data must be one of {DATA_MODES}, got {self.data!r}")
        self._check_rejection()
        self._check_governor()
        self._check_baseline()
        if self.keep not in ("success", "all"):
            raise ValueError(f"keep must be 'success' or 'all', got {self.keep!r}")
        if not 0.0 <= self.val_fraction < 1.0:
            raise ValueError(f"val_fraction must be in [0, 1), got {self.val_fraction!r}")
        if self.train_minutes is not None and not self.train_minutes > 0:
            raise ValueError(f"train_minutes must be > 0, got {self.train_minutes!r}")
        for name in ("lr", "lr_final"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")
        for name in ("max_attempts", "max_steps", "threads"):
            value = getattr(self, name)
            if value is not None and (not isinstance(value, int) or value < 1):
                raise ValueError(f"{name} must be None or an int >= 1, got {value!r}")

    def _check_rejection(self) -> None:
        """Check ``on_reject``, ``max_success_drop`` and ``min_speed``."""
        if self.on_reject not in REJECT_MODES:
            raise ValueError(f"on_reject must be one of {REJECT_MODES}, got {self.on_reject!r}")
        if self.max_success_drop is not None and not (
            isinstance(self.max_success_drop, int | float)
            and not isinstance(self.max_success_drop, bool)
            and 0.0 <= self.max_success_drop <= 1.0
        ):
            raise ValueError(
                f"max_success_drop must be None or a fraction in [0, 1], got "
                f"{self.max_success_drop!r}"
            )
        if not (
            isinstance(self.min_speed, int | float)
            and not isinstance(self.min_speed, bool)
            and math.isfinite(self.min_speed)
            and self.min_speed > 1.0
        ):
            raise ValueError(f"min_speed must be a number > 1, got {self.min_speed!r}")

    def _check_governor(self) -> None:
        """Check the governor's settings and store them complete (without ``max_speed``)."""
        if self.governor is None:
            return
        from dpl_aug_env.wrappers.governor import SpeedGovernor

        if "max_speed" in self.governor:
            raise ValueError(
                "governor takes its max_speed from the round's speed: leave it out "
                f"(got {self.governor!r})"
            )
        settings = SpeedGovernor.coerce({**self.governor, "max_speed": self.speed}).to_dict()
        del settings["max_speed"]
        object.__setattr__(self, "governor", settings)

    def _check_baseline(self) -> None:
        """Check ``baseline`` against the speed and store ``baseline_rounds`` sorted."""
        if self.baseline and self.speed <= 1.0:
            raise ValueError(
                f"baseline needs speed > 1 (the demonstrations are downsampled by the rounds' "
                f"speed-up), got speed {self.speed:g}"
            )
        if self.baseline_rounds is None:
            return
        rounds = tuple(self.baseline_rounds)
        if not rounds or any(
            isinstance(r, bool) or not isinstance(r, int) or r < 1 for r in rounds
        ):
            raise ValueError(
                f"baseline_rounds must be None or round numbers >= 1, got {self.baseline_rounds!r}"
            )
        if max(rounds) > self.rounds:
            raise ValueError(
                f"baseline_rounds {sorted(set(rounds))} name a round after the last one "
                f"(rounds={self.rounds})"
            )
        object.__setattr__(self, "baseline_rounds", tuple(sorted(set(rounds))))

    def to_dict(self) -> dict[str, Any]:
        """Plain values (for the state file)."""
        return asdict(self)
