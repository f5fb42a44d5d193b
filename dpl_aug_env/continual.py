"""Continual learning on MPC-augmented data: rounds that make the imitation policy natively fast.

One round (:func:`run_continual`):

1. **Augment.** The current SARNN runs at ``speed`` x through
   :class:`~dpl_aug_env.wrappers.SpeedSmoothingWrapper` with the smoother (MPC: its reference is
   the policy's recursive prediction over ``preview`` waypoints); the successful episodes are
   recorded, resampled to the 10 Hz policy period (:func:`dpl_aug_env.data.collect`). Each round
   rolls out on its own seeds, disjoint from the evaluation seeds.
2. **Fine-tune.** The current checkpoint is trained further on the round's episodes
   (``data="new"``), or on the demonstrations plus every round's episodes so far (``data="all"``),
   with a held-out split by episode and the best weights kept.
3. **Evaluate natively.** The new policy runs at 1x, by linear interpolation (the env's own
   timing), on the evaluation seeds; success, task time and the motion's mean |v|, |a|, |j| are
   measured by the Table I protocol (:func:`dpl_aug_env.table1.run_condition`: the measured joints
   at 5 ms, from the start to the step that succeeds).

Round 0 is the starting policy evaluated the same way. ``speedup_vs_demos`` is the mean task time
of the demonstrations over the round's mean task time. With ``compare_sped_up`` the starting
policy is also run at ``speed`` x by linear interpolation on the evaluation seeds: the sped-up
motion that the natively fast policy should beat in smoothness.

Everything a run produces lives in its work directory (datasets, one checkpoint per round, the
state file); a stopped run started again with the same settings goes on from the last finished
step: collections resume by themselves, finished fine-tunes and evaluations are reused.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dpl_aug_env._jsonio import json_ready, write_json
from dpl_aug_env._registration import DEFAULT_ENV_ID, V0_ENV_ID
from dpl_aug_env.data.store import DEMOS_DATASET_ID
from dpl_aug_env.rollout import NamedPolicy, check_workers
from dpl_aug_env.validation import check_positive_int, check_speed

DATA_MODES = ("new", "all")
"""What a round fine-tunes on: ``new`` (the round's augmented episodes only) or ``all`` (the
demonstrations and every round's augmented episodes so far)."""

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
        Fine-tuning epochs per round (at most; see ``train_minutes``).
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
    """

    rounds: int = 2
    speed: float = 2.0
    smoother: str = "mpc"
    preview: int = 5
    episodes: int = 20
    keep: str = "success"
    collect_seed: int = 2000
    max_attempts: int | None = None
    data: str = "new"
    epochs: int = 150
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

    def __post_init__(self) -> None:
        from dpl_aug_env.smoothing import list_smoothers

        for name in ("rounds", "preview", "episodes", "epochs", "eval_episodes"):
            check_positive_int(getattr(self, name), name)
        check_speed(self.speed)
        if self.smoother not in list_smoothers():
            raise ValueError(
                f"unknown smoother {self.smoother!r}; available: {', '.join(list_smoothers())}"
            )
        if self.data not in DATA_MODES:
            raise ValueError(f"data must be one of {DATA_MODES}, got {self.data!r}")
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
            {"seed": e["seed"], "success": e["success"], "task_time_s": e["task_time_s"]}
            for e in row["per_episode"]
        ],
    }


def _plan(settings: Any) -> Any:
    """Drop the number of rounds from the settings (a run can be extended by more rounds)."""
    if not isinstance(settings, dict) or not isinstance(settings.get("config"), dict):
        return settings
    return {**settings, "config": {k: v for k, v in settings["config"].items() if k != "rounds"}}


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
        Holds ``datasets/`` (the rounds' Minari datasets), ``round{r}.pt`` (round r's
        checkpoint, with its loss curves) and ``state.json`` (the result so far).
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
        Processes running the evaluations (the results do not depend on it).
    env_id : str
        Registered env id of the rollouts and evaluations.

    Returns
    -------
    dict
        JSON-ready: ``settings``, ``demos_task_time_s`` [s], ``demos_episodes``, ``rounds``
        (one row per round, round 0 the starting policy: :data:`ROUND_KEYS`,
        ``tracking_rmse``, ``eval_episodes``, ``per_episode``, and for rounds >= 1
        ``collection`` and ``training``), ``sped_up``
        (the starting policy at ``speed`` x by linear interpolation, if ``compare_sped_up``),
        ``wall_time_s``.

    Raises
    ------
    ValueError
        Bad settings, a work directory holding a run with other settings (without
        ``overwrite``), missing demonstrations or an unreadable checkpoint.
    """
    from dpl_aug_env.data import collect, load_training_episodes
    from dpl_aug_env.policies import load_checkpoint
    from dpl_aug_env.policies.checkpoint import default_checkpoint_path
    from dpl_aug_env.policies.train import TrainConfig, train_sarnn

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
    state["demos_task_time_s"] = demos_time
    state["demos_episodes"] = demo_ids
    seeds = list(range(config.eval_seed, config.eval_seed + config.eval_episodes))
    done = {row["round"]: row for row in state["rounds"]}

    def save() -> None:
        state["rounds"] = [done[r] for r in sorted(done) if r <= config.rounds]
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
        log(f"round 0 at {config.speed:g}x (linear): " + _round_line(state["sped_up"]))
        save()
    current = initial_path
    for index in range(1, config.rounds + 1):
        ckpt_path = work / f"round{index}.pt"
        if index in done and ckpt_path.exists():
            current = ckpt_path
            continue
        dataset_id = round_dataset_id(index)
        collection = collect(
            str(current),
            dataset_id,
            root=datasets,
            episodes=config.episodes,
            first_seed=config.collect_seed + 1000 * (index - 1),
            speed=config.speed,
            smoother=config.smoother,
            preview=config.preview,
            keep=config.keep,
            max_attempts=config.max_attempts,
            max_steps=config.max_steps,
            progress=progress,
            overwrite=overwrite,
            env_id=env_id,
            description=f"continual-learning round {index}: {config.speed:g}x with "
            f"{config.smoother}, policy {current}",
        )
        log(
            f"round {index}: collected {collection.episodes} episodes at {config.speed:g}x "
            f"({collection.successes}/{collection.attempts} rollouts succeeded)"
        )
        if collection.episodes == 0:
            raise ValueError(
                f"round {index}: no episode to train on ({collection.attempts} rollouts, "
                f"none kept with keep={config.keep!r}); raise max_attempts or use keep='all'"
            )
        specs = [dataset_id]
        if config.data == "all":
            specs = [round_dataset_id(r) for r in range(1, index + 1)]
        train, val, summary = load_training_episodes(
            specs, str(datasets), config.val_fraction, config.seed
        )
        if config.data == "all":
            demo_train, demo_val, demo_summary = load_training_episodes(
                [demos], None if demos_root is None else str(demos_root), config.val_fraction,
                config.seed,
            )  # fmt: skip
            train, val = demo_train + train, (demo_val or []) + (val or [])
            summary = {"demos": demo_summary, "augmented": summary}
        train_config = TrainConfig(
            epochs=config.epochs,
            lr=config.lr,
            lr_final=min(config.lr_final, config.lr),
            val_fraction=config.val_fraction,
            seed=config.seed + index,
            threads=config.threads,
            time_limit_s=None if config.train_minutes is None else 60 * config.train_minutes,
        )
        result = train_sarnn(
            train,
            train_config,
            val_episodes=val if val else None,
            init=current,
            out=ckpt_path,
            progress=progress,
            metadata={"data": summary, "continual_round": index, "env_id": env_id},
        )
        log(
            f"round {index}: fine-tuned {result.metadata['epochs_run']} epochs in "
            f"{result.wall_time_s / 60:.1f} min (best epoch {result.best_epoch})"
        )
        row = evaluate_at_speed(
            ckpt_path, seeds, 1.0, config.max_steps, progress, f"round {index}", **evaluation
        )
        done[index] = {
            **_round_row(index, row, demos_time),
            "checkpoint": str(ckpt_path),
            "collection": collection.to_json(),
            "training": {
                "epochs_run": result.metadata["epochs_run"],
                "best_epoch": result.best_epoch,
                "best_loss": result.best_loss,
                "wall_time_s": result.wall_time_s,
                "train_episodes": len(result.metadata["train_episodes"]),
                "val_episodes": len(result.metadata["val_episodes"]),
                "train_frames": result.metadata["train_frames"],
                "threads": result.metadata["threads"],
                "data": specs if config.data == "new" else [demos, *specs],
            },
        }
        log(_round_line(done[index]))
        save()
        current = ckpt_path
    save()
    return json_ready(state)


def _round_line(row: dict[str, Any]) -> str:
    return (
        f"round {row['round']}: success {row['success_rate']:.0%}, task time "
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
    """Return the rounds as a Markdown table (round 0 is the starting policy; all at 1x)."""
    lines = [
        "| round | success | task time [s] | speed-up vs demos | mean abs vel [rad/s] "
        "| mean abs acc [rad/s^2] | mean abs jerk [rad/s^3] |",
        "|---|---|---|---|---|---|---|",
    ]
    rows = list(result["rounds"])
    sped_up = result.get("sped_up")

    def line(label: str, row: dict[str, Any]) -> str:
        rate = row["success_rate"]
        return (
            f"| {label} | {_fmt(None if rate is None else 100 * rate, '.0f')} % "
            f"| {_fmt(row['mean_task_time_s'], '.2f')} | {_fmt(row['speedup_vs_demos'], '.2f')}x "
            f"| {_fmt(row['mean_abs_vel'], '.3f')} | {_fmt(row['mean_abs_acc'], '.3f')} "
            f"| {_fmt(row['mean_abs_jerk'], '.2f')} |"
        )

    for row in rows:
        lines.append(line(str(row["round"]), row))
    if sped_up is not None:
        lines.append(line(f"0 at {sped_up['speed']:g}x, linear", sped_up))
    demos = result.get("demos_task_time_s")
    lines.append("")
    lines.append(
        f"Demonstrations' mean task time: {_fmt(demos, '.2f')} s. Rounds >= 1: fine-tuned on "
        f"{result['settings']['config']['speed']:g}x {result['settings']['config']['smoother']} "
        "rollouts of the previous round's policy, evaluated at 1x."
    )
    return "\n".join(lines)
