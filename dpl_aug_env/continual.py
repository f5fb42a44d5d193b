"""Continual learning on MPC-augmented data: rounds that make the imitation policy natively fast.

One round (:func:`run_continual`):

1. **Augment.** The last kept SARNN runs at the round's speed through
   :class:`~dpl_aug_env.wrappers.SpeedSmoothingWrapper` with the smoother (MPC: its reference is
   the policy's recursive prediction over ``preview`` waypoints); the successful episodes are
   recorded, resampled to the 10 Hz policy period (:func:`dpl_aug_env.data.collect`). Each round
   rolls out on its own seeds, disjoint from the evaluation seeds.
2. **Fine-tune.** That checkpoint is trained further, by its own recorded recipe, on the round's
   episodes (``data="new"``), or on the demonstrations plus every kept round's episodes so far
   (``data="all"``), with a held-out split by episode and the best weights kept.
3. **Evaluate natively.** The new policy runs at 1x, by linear interpolation (the env's own
   timing), on the evaluation seeds; success, task time and the motion's mean |v|, |a|, |j| are
   measured by the Table I protocol (:func:`dpl_aug_env.table1.run_condition`: the measured joints
   at 5 ms, from the start to the step that succeeds).
4. **Keep or not.** A round whose success is more than ``max_success_drop`` below round 0's is
   not kept: the next round starts again from the last kept checkpoint, slower
   (:func:`plan_next_round`).

With ``baseline``, the kept rounds (or those of ``baseline_rounds``) are each paired with the
simpler alternative on the same seeds: the starting checkpoint fine-tuned on the demonstrations
downsampled by the round's target speed-up. The baselines run once the rounds are done, the
last round's first, so that a run cut short has its furthest comparison.

Round 0 is the starting policy evaluated the same way. ``speedup_vs_demos`` is the mean task time
of the demonstrations over the round's mean task time. With ``compare_sped_up`` the starting
policy is also run at ``speed`` x by linear interpolation on the evaluation seeds: the sped-up
motion that the natively fast policy should beat in smoothness.

Everything a run produces lives in its work directory (datasets, the downsampled demonstrations
of the baseline, one checkpoint per round and per baseline, the state file); a stopped run
started again with the same settings goes on from the last finished step: collections resume
by themselves, finished fine-tunes and evaluations are reused.

The loop is :class:`ContinualLearning`, one method per step: collect a round, fine-tune,
evaluate and keep the round or not, run a baseline
(:meth:`ContinualLearning.collect_round`, :meth:`ContinualLearning.fine_tune_round`,
:meth:`ContinualLearning.evaluate_round`, :meth:`ContinualLearning.run_baseline`); the state
file is a :class:`ContinualState`, versioned by :data:`STATE_VERSION`.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from dpl_aug_env._jsonio import json_ready, write_json
from dpl_aug_env._registration import DEFAULT_ENV_ID, V0_ENV_ID
from dpl_aug_env.data.store import DEMOS_DATASET_ID
from dpl_aug_env.playback import MPC_PREVIEW
from dpl_aug_env.policies.factory import NamedPolicy
from dpl_aug_env.rollout import check_workers
from dpl_aug_env.stats import format_rate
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


def round_dataset_id(round_index: int) -> str:
    """Minari id of round ``round_index``'s augmented dataset."""
    return f"dpl_aug_env/continual-round{round_index}-v0"


def baseline_dataset_id(round_index: int) -> str:
    """Minari id of the downsampled demonstrations paired with round ``round_index``."""
    return f"dpl_aug_env/continual-baseline{round_index}-v0"


def demos_task_time(
    dataset_id: str, root: str | Path | None, episode_ids: list[int] | None = None
) -> float:
    """Mean task time [s] of a dataset's successful episodes (NaN if none succeeded).

    Parameters
    ----------
    dataset_id : str
    root : path, optional
        Datasets directory.
    episode_ids : list of int, optional
        Only these episodes (default: all).
    """
    from dpl_aug_env.data import episode_metadata, open_dataset

    meta = episode_metadata(open_dataset(dataset_id, root), episode_ids)
    times = [m["task_time_s"] for m in meta if m.get("success")]
    return float(np.mean(times)) if times else math.nan


def trained_episode_ids(metadata: dict[str, Any], dataset_id: str) -> list[int] | None:
    """Episode ids of ``dataset_id`` a checkpoint was trained and validated on, if it names them.

    Checkpoints written by ``dpl-aug train`` on Minari data list their episodes as
    ``"<dataset id>#<episode id>"`` under ``train_episodes`` and ``val_episodes``.
    """
    names = list(metadata.get("train_episodes", [])) + list(metadata.get("val_episodes", []))
    ids = sorted(
        int(name.rsplit("#", 1)[1])
        for name in names
        if isinstance(name, str) and name.rsplit("#", 1)[0] == dataset_id
    )
    return ids or None


def evaluate_at_speed(
    checkpoint: str | Path | None,
    seeds: list[int],
    speed: float = 1.0,
    max_steps: int | None = None,
    progress: bool = True,
    desc: str = "evaluate",
    *,
    workers: int = 1,
    env_id: str = DEFAULT_ENV_ID,
) -> dict[str, Any]:
    """Run a SARNN checkpoint by linear interpolation at ``speed`` on ``seeds``; Table I's row.

    Parameters
    ----------
    checkpoint : path or None
        SARNN checkpoint (None: the packaged one).
    seeds : list of int
        Episode seeds.
    speed : float
        Speed multiplier (1: the policy's own timing).
    max_steps : int, optional
        Policy steps per episode at most.
    progress : bool
        Show a progress bar.
    desc : str
        The progress bar's label.
    workers : int
        Processes running the episodes (the row does not depend on it).
    env_id : str
        Registered env id.

    Returns
    -------
    dict
        The row of :func:`dpl_aug_env.table1.run_condition` (``success_rate``,
        ``mean_task_time_s`` [s], ``mean_abs_vel`` [rad/s], ``mean_abs_acc`` [rad/s²],
        ``mean_abs_jerk`` [rad/s³], ``per_episode``, ...).
    """
    from tqdm import tqdm

    from dpl_aug_env.table1 import Condition, run_condition

    policy = NamedPolicy("sarnn", None if checkpoint is None else str(checkpoint))
    bar = tqdm(total=len(seeds), desc=desc, unit="ep", disable=not progress)
    try:
        out = run_condition(
            Condition("linear", float(speed)),
            seeds,
            policy,
            preview=1,
            on_episode=lambda: bar.update(1),
            env_kwargs={"obs_mode": "pixels"},
            max_steps=max_steps,
            workers=workers,
            env_id=env_id,
        )
    finally:
        bar.close()
    return out["row"]


def _round_row(index: int, row: dict[str, Any], demos_time: float) -> dict[str, Any]:
    task_time = row["mean_task_time_s"]
    speedup = demos_time / task_time if math.isfinite(task_time) and task_time > 0 else math.nan
    return {
        "round": index,
        "success_rate": row["success_rate"],
        "success_ci95": row["success_ci95"],
        "mean_task_time_s": task_time,
        "speedup_vs_demos": speedup,
        "mean_abs_vel": row["mean_abs_vel"],
        "mean_abs_acc": row["mean_abs_acc"],
        "mean_abs_jerk": row["mean_abs_jerk"],
        "tracking_rmse": row["tracking_rmse"],
        "eval_episodes": row["episodes"],
        "per_episode": [
            {
                "seed": e["seed"],
                "success": e["success"],
                "task_time_s": e["task_time_s"],
                **{key: e["metrics"][key] for key in EPISODE_METRICS},
            }
            for e in row["per_episode"]
        ],
    }


def round_kept(success_rate: float, reference_rate: float, max_drop: float | None) -> bool:
    """Whether a round's native success is within ``max_drop`` of round 0's (always, for None).

    Parameters
    ----------
    success_rate, reference_rate : float
        The round's and round 0's success rates, in [0, 1].
    max_drop : float or None
        Largest drop kept (a fraction: 0.05 is 5 points).
    """
    if max_drop is None:
        return True
    return success_rate >= reference_rate - max_drop - 1e-12


@dataclass(frozen=True)
class RoundPlan:
    """Where the next round starts, from the rounds finished so far (:func:`plan_next_round`).

    Attributes
    ----------
    checkpoint : str
        The last kept checkpoint (the starting one if no round was kept).
    speed : float or None
        The next round's augmentation speed; None: the loop stops (``stop_reason`` says why).
    target_speedup : float
        Product of the kept rounds' speeds: how much faster than the starting policy the last
        kept one was trained to move.
    stop_reason : str or None
    """

    checkpoint: str
    speed: float | None
    target_speedup: float
    stop_reason: str | None = None


def plan_next_round(
    rows: list[dict[str, Any]], config: ContinualConfig, initial: str | Path
) -> RoundPlan:
    """Decide the next round from the finished rounds >= 1, in order.

    A kept round (``accepted``) moves the start to its checkpoint and multiplies the target
    speed-up by the pace its rollouts ran at (``achieved_speed``: its speed, or under a governor
    the mean pace of its kept rollouts); the next round runs at the same speed. A round that
    was not kept leaves the start where it was; with ``on_reject="slower"`` the next round runs
    at a speed halfway between 1x and the rejected one, unless that is below ``min_speed``, and
    with ``"stop"`` the loop ends. Rows without ``accepted`` (written before rounds could be
    rejected) count as kept at ``config.speed``.
    """
    checkpoint, speed, target = str(initial), float(config.speed), 1.0
    for row in rows:
        row_speed = float(row.get("speed", config.speed))
        if row.get("accepted", True):
            achieved = float(row.get("achieved_speed", row_speed))
            checkpoint, speed, target = str(row["checkpoint"]), row_speed, target * achieved
            continue
        if config.on_reject == "stop":
            return RoundPlan(
                checkpoint, None, target, f"round {row['round']} lowered success; on_reject=stop"
            )
        speed = 1.0 + (row_speed - 1.0) / 2.0
        if speed < config.min_speed:
            return RoundPlan(
                checkpoint,
                None,
                target,
                f"round {row['round']} at {row_speed:g}x lowered success and the next speed, "
                f"{speed:g}x, is below min_speed {config.min_speed:g}x",
            )
    return RoundPlan(checkpoint, speed, target)


def compare_rounds(first: dict[str, Any], second: dict[str, Any]) -> dict[str, Any]:
    """Compare two rows evaluated on the same seeds (rounds, or a round and its baseline).

    Returns
    -------
    dict
        ``success_test`` (:func:`dpl_aug_env.stats.paired_success_test`; ``first_only``
        counts the seeds only ``first`` succeeds on); for ``task_time`` (on the seeds both
        succeed on), ``vel``, ``acc`` and ``jerk`` (mean |v|, |a|, |j| over all episodes), the
        relative change ``mean(first) / mean(second) - 1`` and its paired bootstrap 95 %
        interval (``*_ci95``, :func:`dpl_aug_env.stats.bootstrap_ratio_interval`; None when
        too few pairs).

    Raises
    ------
    ValueError
        If the rows did not run the same seeds, or lack per-episode metrics.
    """
    from dpl_aug_env.stats import bootstrap_ratio_interval, paired_success_test

    a, b = first["per_episode"], second["per_episode"]
    if [e["seed"] for e in a] != [e["seed"] for e in b]:
        raise ValueError("the two rows did not run the same seeds; they cannot be paired")
    if not all(key in e for e in [*a, *b] for key in EPISODE_METRICS):
        raise ValueError(f"the rows' per_episode entries lack {EPISODE_METRICS}")
    out: dict[str, Any] = {
        "success_test": paired_success_test([e["success"] for e in a], [e["success"] for e in b])
    }
    both = [x["success"] and y["success"] for x, y in zip(a, b, strict=True)]
    series = {
        "task_time": (
            [x["task_time_s"] if ok else math.nan for x, ok in zip(a, both, strict=True)],
            [y["task_time_s"] if ok else math.nan for y, ok in zip(b, both, strict=True)],
        ),
        **{
            name: ([e[key] for e in a], [e[key] for e in b])
            for name, key in (
                ("vel", "mean_abs_vel"), ("acc", "mean_abs_acc"), ("jerk", "mean_abs_jerk")
            )
        },
    }  # fmt: skip
    for name, (ours, theirs) in series.items():
        x, y = np.asarray(ours, dtype=float), np.asarray(theirs, dtype=float)
        keep = np.isfinite(x) & np.isfinite(y)
        out[name] = float(x[keep].mean() / y[keep].mean() - 1.0) if keep.any() else math.nan
        out[f"{name}_ci95"] = bootstrap_ratio_interval(x, y)
    return out


EXTENDABLE = ("rounds", "baseline", "baseline_rounds")
"""Settings a run may change when it is started again: more rounds, baselines added."""

_WRITTEN_BEFORE = {
    "max_success_drop": None,
    "on_reject": "slower",
    "min_speed": 1.1,
    "governor": None,
    "conv_precision": None,
    "smoother_options": {},
}
"""What a state file written before these settings existed ran with (every round kept)."""


def _plan(settings: Any) -> Any:
    """Return the settings a restarted run must share with the state file's.

    The number of rounds and the baseline may change (a run can be extended); settings a state
    file predates count as the behaviour it was written with (:data:`_WRITTEN_BEFORE`); a
    packaged starting checkpoint is named by its file, wherever the package lies. Where the
    demonstrations lie (``demos_root``) is left out: the run checks the demonstrations
    themselves (:func:`_check_same_demos`).
    """
    if not isinstance(settings, dict) or not isinstance(settings.get("config"), dict):
        return settings
    config = {**_WRITTEN_BEFORE, **settings["config"]}
    from dpl_aug_env.policies.checkpoint import CHECKPOINT_DIR

    initial = settings.get("initial")
    if isinstance(initial, str) and Path(initial).parent.parts[-3:] == CHECKPOINT_DIR.parts[-3:]:
        initial = f"packaged:{Path(initial).name}"  # the same file in another checkout
    return {
        **{k: v for k, v in settings.items() if k != "demos_root"},
        "initial": initial,
        "config": {k: v for k, v in config.items() if k not in EXTENDABLE},
    }


def _check_same_demos(
    state: dict[str, Any], work: Path, demos: str, episodes: list[int] | None, task_time: float
) -> None:
    """Refuse to resume a run whose demonstrations were other ones than those found now.

    The episodes the starting checkpoint names and their mean task time [s] identify them
    (a state file written before they were recorded is not checked).
    """
    before = state.get("demos_episodes", "unrecorded")
    before_time = state.get("demos_task_time_s")
    if before == "unrecorded" or before_time is None:
        return
    same_time = (math.isnan(before_time) and math.isnan(task_time)) or math.isclose(
        before_time, task_time, rel_tol=1e-9
    )
    if before != episodes or not same_time:
        raise ValueError(
            f"{work} was run on other demonstrations of {demos} (episodes {before}, mean task "
            f"time {before_time:.6g} s) than the ones found now (episodes {episodes}, "
            f"{task_time:.6g} s): point --demos-root at the dataset it used, pass --overwrite, "
            "or choose another --out"
        )


STATE_VERSION = 1
"""Version of the state file's layout (:class:`ContinualState`); a file without one is version
1, the layout before it was numbered."""

Source = tuple[list[str], Path | str | None]
"""Datasets a fine-tune reads: Minari ids and their datasets directory."""


@dataclass
class ContinualState:
    """What a continual-learning run has finished: its state file, ``state.json``.

    Attributes
    ----------
    settings : dict
        The run's settings (``env_id``, ``config``, ``initial``, ``demos``, ``demos_root``).
    rounds : dict of int to dict
        Finished rounds by number (0: the starting policy); see :func:`run_continual`.
    baselines : dict of int to dict
        Finished baselines by the round they are paired with.
    sped_up : dict or None
        The starting policy at the run's speed by linear interpolation, once evaluated.
    stopped : str or None
        Why the loop ended before its last round.
    demos_task_time_s : float or None
        Mean task time of the demonstrations [s] (None: not recorded yet).
    demos_episodes : list of int or None
        The demonstrations the starting checkpoint was trained on (None: all of them).
    wall_time_s : float
        Wall time of every session of the run so far [s].
    """

    settings: dict[str, Any]
    rounds: dict[int, dict[str, Any]] = field(default_factory=dict)
    baselines: dict[int, dict[str, Any]] = field(default_factory=dict)
    sped_up: dict[str, Any] | None = None
    stopped: str | None = None
    demos_task_time_s: float | None = None
    demos_episodes: list[int] | None = None
    wall_time_s: float = 0.0

    def to_json(self) -> dict[str, Any]:
        """Return the state file's contents (rows after ``settings.config.rounds`` left out).

        Returns
        -------
        dict
            ``state_version``, ``settings``, ``rounds`` and ``baseline`` (lists of rows in
            round order), ``sped_up``, ``wall_time_s``, ``demos_task_time_s``,
            ``demos_episodes`` and ``stopped``.
        """
        last = self.settings.get("config", {}).get("rounds", math.inf)
        return {
            "state_version": STATE_VERSION,
            "settings": self.settings,
            "rounds": [self.rounds[r] for r in sorted(self.rounds) if r <= last],
            "sped_up": self.sped_up,
            "wall_time_s": self.wall_time_s,
            "demos_task_time_s": self.demos_task_time_s,
            "demos_episodes": self.demos_episodes,
            "stopped": self.stopped,
            "baseline": [self.baselines[r] for r in sorted(self.baselines) if r <= last],
        }

    @classmethod
    def from_json(cls, data: Any, path: str | Path = "the state") -> ContinualState:
        """Read a state file's contents (any version up to :data:`STATE_VERSION`).

        A file written before the env id was recorded ran on v0.

        Raises
        ------
        ValueError
            If ``data`` is not a state of a known version (the message names ``path``).
        """

        def corrupt(problem: str) -> ValueError:
            return ValueError(
                f"{path} is not a continual-learning state file ({problem}); remove it or pass "
                "overwrite=True (--overwrite) to start again"
            )

        if not isinstance(data, dict):
            return_type = type(data).__name__
            raise corrupt(f"it holds a {return_type}, not an object")
        version = data.get("state_version", 1)
        if version not in range(1, STATE_VERSION + 1):
            raise corrupt(
                f"state_version {version!r}; this package reads versions 1 to {STATE_VERSION}"
            )
        missing = [key for key in ("settings", "rounds") if key not in data]
        if missing or not isinstance(data["settings"], dict):
            raise corrupt(f"no {' or '.join(missing) or 'settings object'}")
        rows = {"rounds": data["rounds"], "baseline": data.get("baseline") or []}
        for key, value in rows.items():
            if not isinstance(value, list) or not all(
                isinstance(row, dict) and isinstance(row.get("round"), int) for row in value
            ):
                raise corrupt(f"{key} is not a list of rows numbered by 'round'")
        settings = {**data["settings"]}
        settings.setdefault("env_id", V0_ENV_ID)  # written before the env id
        return cls(
            settings=settings,
            rounds={row["round"]: row for row in rows["rounds"]},
            baselines={row["round"]: row for row in rows["baseline"]},
            sped_up=data.get("sped_up"),
            stopped=data.get("stopped"),
            demos_task_time_s=data.get("demos_task_time_s"),
            demos_episodes=data.get("demos_episodes"),
            wall_time_s=float(data.get("wall_time_s", 0.0)),
        )

    @classmethod
    def load(cls, path: str | Path) -> ContinualState | None:
        """Read ``path`` (None if there is no such file).

        Raises
        ------
        ValueError
            If the file is not readable JSON or not a state file.
        """
        path = Path(path)
        if not path.exists():
            return None
        try:
            data = json.loads(path.read_text())
        except json.JSONDecodeError as error:
            raise ValueError(
                f"{path} is not readable JSON ({error}); remove it or pass overwrite=True "
                "(--overwrite) to start again"
            ) from error
        return cls.from_json(data, path)

    def save(
        self, path: str | Path, *, env_id: str | None = None, checkpoint: str | Path | None = None
    ) -> None:
        """Write :meth:`to_json` to ``path``, stamped with its provenance (env id, checkpoint)."""
        write_json(path, self.to_json(), env_id=env_id, checkpoint=checkpoint)


class ContinualLearning:
    """One continual-learning run in its work directory, step by step (see :func:`run_continual`).

    The constructor checks the settings against the state file and the demonstrations;
    :meth:`run` goes through the steps not finished yet: :meth:`evaluate_start`,
    :meth:`evaluate_sped_up`, then per round :meth:`plan`, :meth:`collect_round`,
    :meth:`fine_tune_round`, :meth:`evaluate_round` (which keeps the round or not), and
    :meth:`run_baselines`.
    """

    def __init__(
        self,
        config: ContinualConfig,
        work_dir: str | Path,
        *,
        initial: str | Path | None = None,
        demos: str = DEMOS_DATASET_ID,
        demos_root: str | Path | None = "out/data",
        overwrite: bool = False,
        progress: bool = True,
        on_update: Callable[[dict[str, Any]], None] | None = None,
        log: Callable[[str], None] = print,
        workers: int = 1,
        env_id: str = DEFAULT_ENV_ID,
    ) -> None:
        from dpl_aug_env.policies import load_checkpoint
        from dpl_aug_env.policies.checkpoint import default_checkpoint_path

        check_workers(workers)
        self.config, self.progress, self.on_update, self.log = config, progress, on_update, log
        self.demos, self.demos_root, self.overwrite = demos, demos_root, overwrite
        self.evaluation = {"workers": workers, "env_id": env_id}
        self.workers, self.env_id = workers, env_id
        self.start = time.perf_counter()
        self.work = Path(work_dir)
        self.work.mkdir(parents=True, exist_ok=True)
        self.datasets = self.work / "datasets"
        self.state_path = self.work / "state.json"
        self.initial = Path(initial) if initial is not None else default_checkpoint_path(env_id)
        self.initial_ckpt = load_checkpoint(self.initial)  # a clear error now, not later
        self.demo_ids = trained_episode_ids(self.initial_ckpt.metadata, demos)
        self.state = self._open_state()
        self.elapsed_before = self.state.wall_time_s
        self.demos_time = demos_task_time(demos, demos_root, self.demo_ids)
        _check_same_demos(self.state.to_json(), self.work, demos, self.demo_ids, self.demos_time)
        self.state.demos_task_time_s = self.demos_time
        self.state.demos_episodes = self.demo_ids
        self.seeds = list(range(config.eval_seed, config.eval_seed + config.eval_episodes))
        self.recipe: Any = None

    def _open_state(self) -> ContinualState:
        """Return the state file's run if it has the same settings, else a new one."""
        settings = {
            "env_id": self.env_id,
            "config": self.config.to_dict(),
            "initial": str(self.initial),
            "demos": self.demos,
            "demos_root": None if self.demos_root is None else str(self.demos_root),
        }
        state = None if self.overwrite else ContinualState.load(self.state_path)
        if state is None:
            return ContinualState(settings)
        if _plan(state.settings) != _plan(settings):
            raise ValueError(
                f"{self.work} holds a continual run with other settings ({state.settings}); "
                f"these are {settings}: pass --overwrite, or choose another --out"
            )
        state.settings = settings  # the same run, perhaps with more rounds
        return state

    def save(self) -> None:
        """Write the state file (and hand the result so far to ``on_update``)."""
        self.state.wall_time_s = self.elapsed_before + time.perf_counter() - self.start
        self.state.save(self.state_path, env_id=self.env_id, checkpoint=self.initial)
        if self.on_update is not None:
            self.on_update(self.state.to_json())

    def run(self) -> dict[str, Any]:
        """Go through the steps not finished yet; return the JSON-ready result."""
        config, state = self.config, self.state
        self.evaluate_start()
        self.evaluate_sped_up()
        self.recipe = _fine_tune_recipe(self.initial_ckpt.metadata, config)
        state.stopped = None
        for index in range(1, config.rounds + 1):
            plan = self.plan(index)
            if plan.speed is None:
                state.stopped = plan.stop_reason
                self.log(f"stopped before round {index}: {plan.stop_reason}")
                break
            if not (index in state.rounds and self.round_checkpoint(index).exists()):
                self.state.baselines.pop(index, None)  # paired with the round this replaces
                collection = self.collect_round(index, plan)
                training = self.fine_tune_round(index, plan)
                self.evaluate_round(index, plan, collection, training)
                self.save()
        if config.baseline:
            self.run_baselines()
        self.save()
        return json_ready(state.to_json())

    def evaluate(self, checkpoint: Path, speed: float, desc: str) -> dict[str, Any]:
        """:func:`evaluate_at_speed` on the evaluation seeds."""
        return evaluate_at_speed(
            checkpoint, self.seeds, speed, self.config.max_steps, self.progress, desc,
            **self.evaluation,
        )  # fmt: skip

    def evaluate_start(self) -> None:
        """Round 0: the starting policy at 1x (once)."""
        if 0 in self.state.rounds:
            return
        row = self.evaluate(self.initial, 1.0, "round 0")
        self.state.rounds[0] = {
            **_round_row(0, row, self.demos_time),
            "checkpoint": str(self.initial),
        }
        self.log(_round_line(self.state.rounds[0]))
        self.save()

    def evaluate_sped_up(self) -> None:
        """Evaluate the starting policy at the run's speed, linearly (once, if asked)."""
        speed = self.config.speed
        if not self.config.compare_sped_up or self.state.sped_up is not None:
            return
        row = self.evaluate(self.initial, speed, f"round 0 at {speed:g}x")
        self.state.sped_up = {**_round_row(0, row, self.demos_time), "speed": speed}
        self.log(_round_line(self.state.sped_up, f"round 0 at {speed:g}x (linear)"))
        self.save()

    def plan(self, index: int) -> RoundPlan:
        """Where round ``index`` starts (:func:`plan_next_round` on the rounds before it)."""
        rows = self.state.rounds
        return plan_next_round(
            [rows[r] for r in sorted(rows) if 1 <= r < index], self.config, self.initial
        )

    def round_checkpoint(self, index: int) -> Path:
        """Round ``index``'s checkpoint file."""
        return self.work / f"round{index}.pt"

    def collect_round(self, index: int, plan: RoundPlan) -> Any:
        """Record round ``index``'s augmented episodes; return the collection's summary.

        Raises
        ------
        ValueError
            If no episode was kept.
        """
        from dpl_aug_env.data import collect
        from dpl_aug_env.playback import Playback

        config = self.config
        governor = None if config.governor is None else {**config.governor, "max_speed": plan.speed}
        collection = collect(
            str(plan.checkpoint),
            round_dataset_id(index),
            root=self.datasets,
            episodes=config.episodes,
            first_seed=config.collect_seed + 1000 * (index - 1),
            playback=Playback(plan.speed, config.smoother, config.preview, config.smoother_options),
            governor=governor,
            keep=config.keep,
            max_attempts=config.max_attempts,
            max_steps=config.max_steps,
            workers=self.workers,
            progress=self.progress,
            overwrite=self.overwrite,
            env_id=self.env_id,
            description=f"continual-learning round {index}: {plan.speed:g}x with "
            f"{config.smoother}, policy {plan.checkpoint}",
        )
        self.log(
            f"round {index}: collected {collection.episodes} episodes at {plan.speed:g}x "
            f"({collection.successes}/{collection.attempts} rollouts succeeded)"
        )
        if collection.episodes == 0:
            raise ValueError(
                f"round {index}: no episode to train on ({collection.attempts} rollouts, "
                f"none kept with keep={config.keep!r}); raise max_attempts or use keep='all'"
            )
        return collection

    def fine_tune_round(self, index: int, plan: RoundPlan) -> dict[str, Any]:
        """Fine-tune the plan's checkpoint on round ``index``'s data; return its figures."""
        rows = self.state.rounds
        kept = [r for r in sorted(rows) if 1 <= r < index and rows[r].get("accepted", True)]
        dataset_id = round_dataset_id(index)
        specs = [dataset_id]
        sources: list[Source] = [(specs, self.datasets)]
        if self.config.data == "all":
            specs = [round_dataset_id(r) for r in kept] + [dataset_id]
            sources = [([self.demos], self.demos_root), (specs, self.datasets)]
        result, training = self.fine_tune(
            sources, plan.checkpoint, self.round_checkpoint(index), self.config.seed + index,
            {"continual_round": index, "speed": plan.speed},
        )  # fmt: skip
        self.log(
            f"round {index}: fine-tuned {training['epochs_run']} epochs in "
            f"{result.wall_time_s / 60:.1f} min (best epoch {training['best_epoch']})"
        )
        data = specs if self.config.data == "new" else [self.demos, *specs]
        return {**training, "data": data}

    def evaluate_round(
        self, index: int, plan: RoundPlan, collection: Any, training: dict[str, Any]
    ) -> None:
        """Evaluate round ``index`` natively, keep it or not, and record its row."""
        from dpl_aug_env.data import episode_metadata, open_dataset

        config, rounds = self.config, self.state.rounds
        row = self.evaluate(self.round_checkpoint(index), 1.0, f"round {index}")
        round_row = _round_row(index, row, self.demos_time)
        achieved = plan.speed
        if config.governor is not None:
            metas = episode_metadata(open_dataset(round_dataset_id(index), self.datasets))
            achieved = float(np.mean([m["mean_speed"] for m in metas]))
        accepted = round_kept(
            round_row["success_rate"], rounds[0]["success_rate"], config.max_success_drop
        )
        rounds[index] = {
            **round_row,
            "checkpoint": str(self.round_checkpoint(index)),
            "start_checkpoint": str(plan.checkpoint),
            "speed": plan.speed,
            "achieved_speed": achieved,
            "target_speedup": plan.target_speedup * achieved,
            "accepted": accepted,
            "vs_round0": _compare_or_none(round_row, rounds[0]),
            "collection": collection.to_json(),
            "training": training,
        }
        self.log(
            _round_line(rounds[index])
            + ("" if accepted else f"; not kept: success fell more than "
               f"{config.max_success_drop:.0%} below round 0's")
        )  # fmt: skip

    def updates_per_epoch(self, episodes: int) -> int:
        """Optimizer updates of one epoch over ``episodes`` training episodes."""
        return math.ceil(episodes / self.recipe.batch_size)

    def fine_tune(
        self, sources: list[Source], init: str | Path, out: Path, seed: int,
        metadata: dict[str, Any], updates: int | None = None,
    ) -> tuple[Any, dict[str, Any]]:  # fmt: skip
        """Fine-tune ``init`` by the recipe on the datasets of ``sources``.

        With ``updates``, the epochs are as many as make that number of optimizer updates on
        these episodes (at least one), and the learning rate anneals over them.
        """
        from dpl_aug_env.data import load_training_episodes
        from dpl_aug_env.policies.train import cosine_lr, train_sarnn

        config = self.config
        train, val, summaries = [], [], []
        for specs, root in sources:
            part_train, part_val, part_summary = load_training_episodes(
                specs, None if root is None else str(root), config.val_fraction, config.seed
            )
            train, val = train + part_train, val + (part_val or [])
            summaries.append(part_summary)
        summary = summaries[0] if len(summaries) == 1 else {"sources": summaries}
        per_epoch = self.updates_per_epoch(len(train))
        epochs = config.epochs if updates is None else max(1, round(updates / per_epoch))
        result = train_sarnn(
            train,
            replace(self.recipe, seed=seed, epochs=epochs),
            val_episodes=val if val else None,
            init=init,
            out=out,
            progress=self.progress,
            metadata={"data": summary, "env_id": self.env_id, **metadata},
        )
        epochs_run = result.metadata["epochs_run"]
        final_lr = cosine_lr(epochs_run - 1, epochs, config.lr, config.lr_final)
        if epochs_run < epochs:
            self.log(
                f"{out.stem}: the {config.train_minutes:g}-minute budget ended the fine-tune at "
                f"epoch {epochs_run} of {epochs}, its learning rate still "
                f"{final_lr:.2g} (not annealed to {config.lr_final:g}): fewer --epochs let the "
                "schedule finish within the budget"
            )
        return result, {
            "epochs_run": epochs_run,
            "updates": epochs_run * per_epoch,
            "final_lr": final_lr,
            "best_epoch": result.best_epoch,
            "best_loss": result.best_loss,
            "wall_time_s": result.wall_time_s,
            "train_episodes": len(result.metadata["train_episodes"]),
            "val_episodes": len(result.metadata["val_episodes"]),
            "train_frames": result.metadata["train_frames"],
            "threads": result.metadata["threads"],
            "conv_precision": self.recipe.conv_precision,
        }

    def run_baselines(self) -> None:
        """Run the baselines asked for and not run yet, the last round's first."""
        config, rounds = self.config, self.state.rounds
        asked = [
            r
            for r in sorted(rounds, reverse=True)
            if 1 <= r <= config.rounds
            and (config.baseline_rounds is None or r in config.baseline_rounds)
        ]
        for index in asked:
            if not rounds[index].get("accepted", True):
                if config.baseline_rounds is not None:
                    self.log(f"baseline {index}: none, round {index} was not kept")
            elif index not in self.state.baselines:
                self.run_baseline(index)

    def downsampled_demos(self, index: int, factor: float) -> Any:
        """Return the demonstrations downsampled by ``factor`` for round ``index``'s baseline."""
        from dpl_aug_env.data.downsample import downsample

        count = None if not self.demo_ids else max(self.demo_ids) + 1
        sampled = downsample(
            self.demos,
            factor,
            self.demos_root,
            out_root=self.datasets,
            dataset_id=baseline_dataset_id(index),
            max_episodes=count,
        )
        if count is not None and sampled.episodes != count:
            raise ValueError(
                f"{sampled.dataset_id} in {self.datasets} holds {sampled.episodes} episodes, not "
                f"the {count} demonstrations of the starting checkpoint: remove it to start again"
            )
        return sampled

    def run_baseline(self, index: int) -> None:
        """Fine-tune the starting policy on the demonstrations downsampled like round ``index``."""
        rounds = self.state.rounds
        # The kept rounds' pace up to this one (also for rows written before they stored it).
        factor = plan_next_round(
            [rounds[r] for r in sorted(rounds) if 1 <= r <= index], self.config, self.initial
        ).target_speedup
        ckpt_path = self.work / f"baseline{index}.pt"
        sampled = self.downsampled_demos(index, factor)
        # As many optimizer updates as the round's fine-tune (its epochs on its episodes).
        paired = rounds[index]["training"]
        updates = paired.get("updates") or paired["epochs_run"] * self.updates_per_epoch(
            paired["train_episodes"]
        )
        result, training = self.fine_tune(
            [([sampled.dataset_id], sampled.root)], self.initial, ckpt_path,
            self.config.seed + index,
            {"continual_baseline_round": index, "downsample_factor": factor}, updates,
        )  # fmt: skip
        self.log(
            f"baseline {index}: fine-tuned on {sampled.dataset_id} for {training['epochs_run']} "
            f"epochs in {result.wall_time_s / 60:.1f} min"
        )
        row = self.evaluate(ckpt_path, 1.0, f"baseline {index}")
        baseline = {
            **_round_row(index, row, self.demos_time),
            "factor": factor,
            "checkpoint": str(ckpt_path),
            "dataset": sampled.dataset_id,
            "training": {**training, "data": [sampled.dataset_id]},
        }
        baseline["round_vs_baseline"] = _compare_or_none(rounds[index], baseline)
        self.state.baselines[index] = baseline
        self.log(_round_line(baseline, f"baseline {index} (demonstrations every {factor:g})"))
        self.save()


def run_continual(
    config: ContinualConfig,
    work_dir: str | Path,
    *,
    initial: str | Path | None = None,
    demos: str = DEMOS_DATASET_ID,
    demos_root: str | Path | None = "out/data",
    overwrite: bool = False,
    progress: bool = True,
    on_update: Callable[[dict[str, Any]], None] | None = None,
    log: Callable[[str], None] = print,
    workers: int = 1,
    env_id: str = DEFAULT_ENV_ID,
) -> dict[str, Any]:
    """Run (or go on with) the continual-learning rounds; return the result.

    Parameters
    ----------
    config : ContinualConfig
    work_dir : path
        Holds ``datasets/`` (the rounds' Minari datasets and the baseline's downsampled
        demonstrations), ``round{r}.pt`` (round r's checkpoint, with its loss curves),
        ``baseline{r}.pt`` (the baseline paired with round r) and ``state.json`` (the result
        so far).
    initial : path, optional
        Starting checkpoint (default: the packaged SARNN, trained on the demonstrations).
    demos : str
        Dataset id of the demonstrations: the mean task time of the episodes the starting
        checkpoint was trained on (all episodes if its metadata does not name them) is the
        speed-up's reference; ``data="all"`` trains on the whole dataset too.
    demos_root : path, optional
        Datasets directory of ``demos``.
    overwrite : bool
        Start again even if ``work_dir`` holds a run with other settings (its datasets and
        checkpoints are replaced).
    progress : bool
        Progress bars.
    on_update : callable, optional
        Called with the result so far after every finished step (to save it elsewhere).
    log : callable
        Receives one line per finished step.
    workers : int
        Processes running the collections and evaluations (the results do not depend on it).
    env_id : str
        Registered env id of the rollouts and evaluations.

    Returns
    -------
    dict
        JSON-ready (:meth:`ContinualState.to_json`): ``state_version``, ``settings``,
        ``demos_task_time_s`` [s], ``demos_episodes``, ``rounds``
        (one row per round, round 0 the starting policy: :data:`ROUND_KEYS`,
        ``tracking_rmse``, ``eval_episodes``, ``per_episode``, and for rounds >= 1 ``speed``,
        ``target_speedup``, ``accepted``, ``start_checkpoint``, ``vs_round0``, ``collection``
        and ``training``), ``baseline`` (rows of the same keys with ``factor``, ``dataset`` and
        ``round_vs_baseline``, for the kept rounds, if ``baseline``), ``sped_up`` (the starting
        policy at ``speed`` x by linear interpolation, if ``compare_sped_up``), ``stopped`` (why
        the loop ended before its last round, or None) and ``wall_time_s``.

    Raises
    ------
    ValueError
        Bad settings, a work directory holding a run with other settings or a state file
        that is not one (without ``overwrite``), missing demonstrations or an unreadable
        checkpoint.
    """
    return ContinualLearning(
        config, work_dir, initial=initial, demos=demos, demos_root=demos_root,
        overwrite=overwrite, progress=progress, on_update=on_update, log=log, workers=workers,
        env_id=env_id,
    ).run()  # fmt: skip


def _compare_or_none(first: dict[str, Any], second: dict[str, Any]) -> dict[str, Any] | None:
    """:func:`compare_rounds`, or None for rows that cannot be paired (a row of an older run)."""
    try:
        return compare_rounds(first, second)
    except ValueError:
        return None


def _fine_tune_recipe(metadata: dict[str, Any], config: ContinualConfig) -> Any:
    """Return the fine-tune's :class:`~dpl_aug_env.policies.train.TrainConfig`.

    The starting checkpoint's own training recipe (its ``train_config``: convolution
    precision, image-loss share, augmentation, frozen attention, loss weights ...), so that a
    round trains the network the way it was trained, with the continual run's schedule: its
    epochs, learning rates, held-out share, threads and time budget. A checkpoint without a
    recorded recipe gets the defaults.
    """
    from dpl_aug_env.policies.sarnn import native_bfloat16
    from dpl_aug_env.policies.train import TrainConfig

    recorded = metadata.get("train_config")
    base = TrainConfig.from_dict(recorded) if isinstance(recorded, dict) else TrainConfig()
    precision = config.conv_precision
    if precision is None:
        precision = base.conv_precision
        if precision == "bfloat16" and not native_bfloat16():
            precision = "float32"  # emulated bf16 is several times slower
    return replace(
        base,
        conv_precision=precision,
        epochs=config.epochs,
        lr=config.lr,
        lr_final=min(config.lr_final, config.lr),
        val_fraction=config.val_fraction,
        threads=config.threads,
        time_limit_s=None if config.train_minutes is None else 60 * config.train_minutes,
        point_ramp_epochs=None,
    )


def _round_line(row: dict[str, Any], label: str | None = None) -> str:
    return (
        f"{label or 'round ' + str(row['round'])}: success {row['success_rate']:.0%}, task time "
        f"{_fmt(row['mean_task_time_s'], '.2f')} s, "
        f"speed-up {_fmt(row['speedup_vs_demos'], '.2f')}x, "
        f"mean |a| {_fmt(row['mean_abs_acc'], '.3f')}, "
        f"mean |j| {_fmt(row['mean_abs_jerk'], '.2f')}"
    )


def _fmt(value: Any, spec: str) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "n/a"
    return format(value, spec)


def format_continual(result: dict[str, Any]) -> str:
    """Return the rounds as a Markdown table (round 0 is the starting policy; all at 1x).

    Success carries its Wilson 95 % interval; rounds >= 1 name their augmentation speed and
    whether they were kept; baseline rows (the starting policy fine-tuned on downsampled
    demonstrations) follow their round, with the paired McNemar p of round against baseline.
    """
    lines = [
        "| round | augmented at | kept | success | task time [s] | speed-up vs demos "
        "| mean abs vel [rad/s] | mean abs acc [rad/s^2] | mean abs jerk [rad/s^3] |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    rows = list(result["rounds"])
    sped_up = result.get("sped_up")
    baselines = {row["round"]: row for row in result.get("baseline") or []}

    def line(label: str, speed: str, kept: str, row: dict[str, Any]) -> str:
        rate, interval = row["success_rate"], row.get("success_ci95")
        success = "n/a" if rate is None else format_rate(rate, interval)
        return (
            f"| {label} | {speed} | {kept} | {success} "
            f"| {_fmt(row['mean_task_time_s'], '.2f')} | {_fmt(row['speedup_vs_demos'], '.2f')}x "
            f"| {_fmt(row['mean_abs_vel'], '.3f')} | {_fmt(row['mean_abs_acc'], '.3f')} "
            f"| {_fmt(row['mean_abs_jerk'], '.2f')} |"
        )

    config = result["settings"]["config"]
    for row in rows:
        if row["round"] == 0:
            lines.append(line("0", "", "", row))
            continue
        kept = "yes" if row.get("accepted", True) else "no"
        speed = f"{row.get('speed', config['speed']):g}x {config['smoother']}"
        if config.get("governor") is not None:
            speed += f", governed (ran at {row['achieved_speed']:.2f}x)"
        lines.append(line(str(row["round"]), speed, kept, row))
        baseline = baselines.get(row["round"])
        if baseline is not None:
            test = baseline.get("round_vs_baseline", {}).get("success_test", {})
            p_value = f", p = {test['p_value']:.2g}" if "p_value" in test else ""
            label = f"baseline {row['round']}: demos every {baseline['factor']:g}{p_value}"
            lines.append(line(label, "", "", baseline))
    if sped_up is not None:
        lines.append(line(f"0 at {sped_up['speed']:g}x, linear", "", "", sped_up))
    demos = result.get("demos_task_time_s")
    lines.append("")
    lines.append(
        f"Demonstrations' mean task time: {_fmt(demos, '.2f')} s. Rounds >= 1: fine-tuned on "
        f"{config['smoother']} rollouts of the last kept round's policy at the speed named, "
        "evaluated at 1x."
    )
    if result.get("stopped"):
        lines.append(f"Stopped: {result['stopped']}.")
    return "\n".join(lines)
