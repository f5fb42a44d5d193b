"""One round of a continual-learning run: its datasets, evaluation, row, and what comes next.

* :func:`round_dataset_id`, :func:`baseline_dataset_id`: the Minari ids a round writes.
* :func:`trained_demos`, :func:`demos_task_time`, :func:`trained_episode_ids`: the
  demonstrations a checkpoint was trained on, their mean task time (the speed-up's reference)
  and the episodes of a dataset it used.
* :func:`evaluate_at_speed`: a checkpoint's Table I row at a speed.
* :func:`round_kept`, :func:`plan_next_round` (:class:`RoundPlan`): whether a round is kept and
  where the next one starts.
* :func:`compare_rounds`: two rows paired on the same seeds.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dpl_aug_env._registration import DEFAULT_ENV_ID
from dpl_aug_env.continual.config import EPISODE_METRICS, ContinualConfig
from dpl_aug_env.policies.factory import NamedPolicy


def round_dataset_id(round_index: int) -> str:
    """Minari id of round ``round_index``'s augmented dataset."""
    return f"dpl_aug_env/continual-round{round_index}-v0"


def baseline_dataset_id(round_index: int, part: int | None = None) -> str:
    """Minari id of the downsampled demonstrations paired with round ``round_index``.

    ``part``: the index of the demonstrations' dataset, when there are several (None: one).
    """
    suffix = "" if part is None else f"-part{part}"
    return f"dpl_aug_env/continual-baseline{round_index}{suffix}-v0"


def trained_demos(metadata: dict[str, Any], env_id: str = DEFAULT_ENV_ID) -> tuple[str, ...]:
    """Return the Minari datasets a checkpoint names as its training data, else the env's.

    ``dpl-aug train`` records them under ``data.dataset_ids``; a checkpoint trained on files,
    or with no such record, gets the env's demonstrations (:func:`demos_dataset_id`).
    """
    from dpl_aug_env.data.store import demos_dataset_id

    ids = (metadata.get("data") or {}).get("dataset_ids")
    if not ids or not all(isinstance(i, str) and not i.endswith(".npz") for i in ids):
        return (demos_dataset_id(env_id),)
    return tuple(ids)


def demos_task_time(
    dataset_id: str | Sequence[str],
    root: str | Path | None,
    episode_ids: list[int] | dict[str, list[int] | None] | None = None,
) -> float:
    """Mean task time [s] of the demonstrations' successful episodes (NaN if none succeeded).

    Parameters
    ----------
    dataset_id : str or tuple of str
        One dataset, or several: their episodes are pooled.
    root : path, optional
        Datasets directory.
    episode_ids : list of int, or dict of str to (list of int or None), optional
        Only these episodes (default: all): a list for one dataset, a dict by dataset id
        (:func:`trained_episode_ids` of each) for several.
    """
    from dpl_aug_env.data import episode_metadata, open_dataset

    ids = (dataset_id,) if isinstance(dataset_id, str) else tuple(dataset_id)
    chosen = episode_ids if isinstance(episode_ids, dict) else {ids[0]: episode_ids}
    times = []
    for one in ids:
        meta = episode_metadata(open_dataset(one, root), chosen.get(one))
        times += [m["task_time_s"] for m in meta if m.get("success")]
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
