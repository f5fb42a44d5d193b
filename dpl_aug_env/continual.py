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
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from dpl_aug_env._jsonio import json_ready, write_json
from dpl_aug_env._registration import DEFAULT_ENV_ID, V0_ENV_ID
from dpl_aug_env.data.store import DEMOS_DATASET_ID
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
        Waypoints the policy predicts per step for the smoother (the MPC's reference).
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
    preview: int = 3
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
        if self.data not in DATA_MODES:
            raise ValueError(f"data must be one of {DATA_MODES}, got {self.data!r}")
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
        if self.governor is not None:
            from dpl_aug_env.wrappers.governor import SpeedGovernor

            if "max_speed" in self.governor:
                raise ValueError(
                    "governor takes its max_speed from the round's speed: leave it out "
                    f"(got {self.governor!r})"
                )
            settings = SpeedGovernor.coerce({**self.governor, "max_speed": self.speed}).to_dict()
            del settings["max_speed"]
            object.__setattr__(self, "governor", settings)
        if self.baseline and self.speed <= 1.0:
            raise ValueError(
                f"baseline needs speed > 1 (the demonstrations are downsampled by the rounds' "
                f"speed-up), got speed {self.speed:g}"
            )
        if self.baseline_rounds is not None:
            rounds = tuple(self.baseline_rounds)
            if not rounds or any(
                isinstance(r, bool) or not isinstance(r, int) or r < 1 for r in rounds
            ):
                raise ValueError(
                    f"baseline_rounds must be None or round numbers >= 1, got "
                    f"{self.baseline_rounds!r}"
                )
            if max(rounds) > self.rounds:
                raise ValueError(
                    f"baseline_rounds {sorted(set(rounds))} name a round after the last one "
                    f"(rounds={self.rounds})"
                )
            object.__setattr__(self, "baseline_rounds", tuple(sorted(set(rounds))))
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


def _read_state(path: Path) -> dict[str, Any] | None:
    if not path.exists():
        return None
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as error:
        raise ValueError(
            f"{path} is not readable JSON ({error}); remove it or pass overwrite=True "
            "(--overwrite) to start again"
        ) from error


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
        JSON-ready: ``settings``, ``demos_task_time_s`` [s], ``demos_episodes``, ``rounds``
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
        Bad settings, a work directory holding a run with other settings (without
        ``overwrite``), missing demonstrations or an unreadable checkpoint.
    """
    from dpl_aug_env.data import collect, episode_metadata, load_training_episodes, open_dataset
    from dpl_aug_env.policies import load_checkpoint
    from dpl_aug_env.policies.checkpoint import default_checkpoint_path
    from dpl_aug_env.policies.train import cosine_lr, train_sarnn

    check_workers(workers)
    evaluation = {"workers": workers, "env_id": env_id}
    start = time.perf_counter()
    work = Path(work_dir)
    work.mkdir(parents=True, exist_ok=True)
    datasets = work / "datasets"
    state_path = work / "state.json"
    initial_path = Path(initial) if initial is not None else default_checkpoint_path(env_id)
    initial_ckpt = load_checkpoint(initial_path)  # a clear error now, not after a collection
    demo_ids = trained_episode_ids(initial_ckpt.metadata, demos)
    settings = {
        "env_id": env_id,
        "config": config.to_dict(),
        "initial": str(initial_path),
        "demos": demos,
        "demos_root": None if demos_root is None else str(demos_root),
    }
    state = None if overwrite else _read_state(state_path)
    if state is not None and isinstance(state.get("settings"), dict):
        state["settings"].setdefault("env_id", V0_ENV_ID)  # written before the env id
    if state is not None and _plan(state.get("settings")) != _plan(settings):
        raise ValueError(
            f"{work} holds a continual run with other settings ({state.get('settings')}); "
            f"these are {settings}: pass --overwrite, or choose another --out"
        )
    if state is not None:
        state["settings"] = settings  # the same run, perhaps with more rounds
    if state is None:
        state = {"settings": settings, "rounds": [], "sped_up": None, "wall_time_s": 0.0}
    elapsed_before = float(state.get("wall_time_s", 0.0))
    demos_time = demos_task_time(demos, demos_root, demo_ids)
    _check_same_demos(state, work, demos, demo_ids, demos_time)
    state["demos_task_time_s"] = demos_time
    state["demos_episodes"] = demo_ids
    seeds = list(range(config.eval_seed, config.eval_seed + config.eval_episodes))
    done = {row["round"]: row for row in state["rounds"]}
    baselines = {row["round"]: row for row in state.get("baseline") or []}

    def save() -> None:
        state["rounds"] = [done[r] for r in sorted(done) if r <= config.rounds]
        state["baseline"] = [baselines[r] for r in sorted(baselines) if r <= config.rounds]
        state["wall_time_s"] = elapsed_before + time.perf_counter() - start
        write_json(state_path, state)
        if on_update is not None:
            on_update(state)

    if 0 not in done:
        row = evaluate_at_speed(
            initial_path, seeds, 1.0, config.max_steps, progress, "round 0", **evaluation
        )
        done[0] = {**_round_row(0, row, demos_time), "checkpoint": str(initial_path)}
        log(_round_line(done[0]))
        save()
    if config.compare_sped_up and state.get("sped_up") is None:
        row = evaluate_at_speed(
            initial_path, seeds, config.speed, config.max_steps, progress,
            f"round 0 at {config.speed:g}x", **evaluation,
        )  # fmt: skip
        state["sped_up"] = {**_round_row(0, row, demos_time), "speed": config.speed}
        log(_round_line(state["sped_up"], f"round 0 at {config.speed:g}x (linear)"))
        save()
    recipe = _fine_tune_recipe(initial_ckpt.metadata, config)
    state["stopped"] = None

    def updates_per_epoch(episodes: int) -> int:
        """Optimizer updates of one epoch over ``episodes`` training episodes."""
        return math.ceil(episodes / recipe.batch_size)

    def fine_tune(
        sources: list[tuple[list[str], Path | str | None]], init: str | Path, out: Path,
        seed: int, metadata: dict[str, Any], updates: int | None = None,
    ) -> tuple[Any, dict[str, Any]]:  # fmt: skip
        """Fine-tune ``init`` by the recipe on the datasets of ``sources`` ((ids, root) pairs).

        With ``updates``, the epochs are as many as make that number of optimizer updates on
        these episodes (at least one), and the learning rate anneals over them.
        """
        train, val, summaries = [], [], []
        for specs, root in sources:
            part_train, part_val, part_summary = load_training_episodes(
                specs, None if root is None else str(root), config.val_fraction, config.seed
            )
            train, val = train + part_train, val + (part_val or [])
            summaries.append(part_summary)
        summary = summaries[0] if len(summaries) == 1 else {"sources": summaries}
        per_epoch = updates_per_epoch(len(train))
        epochs = config.epochs if updates is None else max(1, round(updates / per_epoch))
        result = train_sarnn(
            train,
            replace(recipe, seed=seed, epochs=epochs),
            val_episodes=val if val else None,
            init=init,
            out=out,
            progress=progress,
            metadata={"data": summary, "env_id": env_id, **metadata},
        )
        epochs_run = result.metadata["epochs_run"]
        final_lr = cosine_lr(epochs_run - 1, epochs, config.lr, config.lr_final)
        if epochs_run < epochs:
            log(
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
            "conv_precision": recipe.conv_precision,
        }

    def run_baseline(index: int) -> None:
        """Fine-tune the starting policy on the demonstrations downsampled like round ``index``."""
        from dpl_aug_env.data.downsample import downsample

        # The kept rounds' pace up to this one (also for rows written before they stored it).
        factor = plan_next_round(
            [done[r] for r in sorted(done) if 1 <= r <= index], config, initial_path
        ).target_speedup
        ckpt_path = work / f"baseline{index}.pt"
        count = None if not demo_ids else max(demo_ids) + 1
        sampled = downsample(
            demos,
            factor,
            demos_root,
            out_root=datasets,
            dataset_id=baseline_dataset_id(index),
            max_episodes=count,
        )
        if count is not None and sampled.episodes != count:
            raise ValueError(
                f"{sampled.dataset_id} in {datasets} holds {sampled.episodes} episodes, not the "
                f"{count} demonstrations of the starting checkpoint: remove it to start again"
            )
        # As many optimizer updates as the round's fine-tune (its epochs on its episodes).
        paired = done[index]["training"]
        updates = paired.get("updates") or paired["epochs_run"] * updates_per_epoch(
            paired["train_episodes"]
        )
        result, training = fine_tune(
            [([sampled.dataset_id], sampled.root)], initial_path, ckpt_path, config.seed + index,
            {"continual_baseline_round": index, "downsample_factor": factor}, updates,
        )  # fmt: skip
        log(
            f"baseline {index}: fine-tuned on {sampled.dataset_id} for {training['epochs_run']} "
            f"epochs in {result.wall_time_s / 60:.1f} min"
        )
        row = evaluate_at_speed(
            ckpt_path, seeds, 1.0, config.max_steps, progress, f"baseline {index}", **evaluation
        )
        baseline = {
            **_round_row(index, row, demos_time),
            "factor": factor,
            "checkpoint": str(ckpt_path),
            "dataset": sampled.dataset_id,
            "training": {**training, "data": [sampled.dataset_id]},
        }
        baseline["round_vs_baseline"] = _compare_or_none(done[index], baseline)
        baselines[index] = baseline
        log(_round_line(baseline, f"baseline {index} (demonstrations every {factor:g})"))
        save()

    for index in range(1, config.rounds + 1):
        plan = plan_next_round(
            [done[r] for r in sorted(done) if 1 <= r < index], config, initial_path
        )
        if plan.speed is None:
            state["stopped"] = plan.stop_reason
            log(f"stopped before round {index}: {plan.stop_reason}")
            break
        ckpt_path = work / f"round{index}.pt"
        if not (index in done and ckpt_path.exists()):
            baselines.pop(index, None)  # paired with the round this one replaces
            dataset_id = round_dataset_id(index)
            collection = collect(
                str(plan.checkpoint),
                dataset_id,
                root=datasets,
                episodes=config.episodes,
                first_seed=config.collect_seed + 1000 * (index - 1),
                speed=plan.speed,
                smoother=config.smoother,
                preview=config.preview,
                governor=(
                    None
                    if config.governor is None
                    else {**config.governor, "max_speed": plan.speed}
                ),
                keep=config.keep,
                max_attempts=config.max_attempts,
                max_steps=config.max_steps,
                workers=workers,
                progress=progress,
                overwrite=overwrite,
                env_id=env_id,
                description=f"continual-learning round {index}: {plan.speed:g}x with "
                f"{config.smoother}, policy {plan.checkpoint}",
            )
            log(
                f"round {index}: collected {collection.episodes} episodes at {plan.speed:g}x "
                f"({collection.successes}/{collection.attempts} rollouts succeeded)"
            )
            if collection.episodes == 0:
                raise ValueError(
                    f"round {index}: no episode to train on ({collection.attempts} rollouts, "
                    f"none kept with keep={config.keep!r}); raise max_attempts or use keep='all'"
                )
            kept_rounds = [
                r for r in sorted(done) if 1 <= r < index and done[r].get("accepted", True)
            ]
            specs = [dataset_id]
            sources: list[tuple[list[str], Path | str | None]] = [(specs, datasets)]
            if config.data == "all":
                specs = [round_dataset_id(r) for r in kept_rounds] + [dataset_id]
                sources = [([demos], demos_root), (specs, datasets)]
            result, training = fine_tune(
                sources, plan.checkpoint, ckpt_path, config.seed + index,
                {"continual_round": index, "speed": plan.speed},
            )  # fmt: skip
            log(
                f"round {index}: fine-tuned {training['epochs_run']} epochs in "
                f"{result.wall_time_s / 60:.1f} min (best epoch {training['best_epoch']})"
            )
            row = evaluate_at_speed(
                ckpt_path, seeds, 1.0, config.max_steps, progress, f"round {index}",
                **evaluation,
            )  # fmt: skip
            round_row = _round_row(index, row, demos_time)
            achieved = plan.speed
            if config.governor is not None:
                achieved = float(
                    np.mean(
                        [
                            m["mean_speed"]
                            for m in episode_metadata(open_dataset(dataset_id, datasets))
                        ]
                    )
                )
            accepted = round_kept(
                round_row["success_rate"], done[0]["success_rate"], config.max_success_drop
            )
            done[index] = {
                **round_row,
                "checkpoint": str(ckpt_path),
                "start_checkpoint": str(plan.checkpoint),
                "speed": plan.speed,
                "achieved_speed": achieved,
                "target_speedup": plan.target_speedup * achieved,
                "accepted": accepted,
                "vs_round0": _compare_or_none(round_row, done[0]),
                "collection": collection.to_json(),
                "training": {
                    **training,
                    "data": specs if config.data == "new" else [demos, *specs],
                },
            }
            log(
                _round_line(done[index])
                + ("" if accepted else f"; not kept: success fell more than "
                   f"{config.max_success_drop:.0%} below round 0's")
            )  # fmt: skip
            save()
    if config.baseline:
        asked = [
            r
            for r in sorted(done, reverse=True)
            if 1 <= r <= config.rounds
            and (config.baseline_rounds is None or r in config.baseline_rounds)
        ]
        for index in asked:
            if not done[index].get("accepted", True):
                if config.baseline_rounds is not None:
                    log(f"baseline {index}: none, round {index} was not kept")
            elif index not in baselines:
                run_baseline(index)
    save()
    return json_ready(state)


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
