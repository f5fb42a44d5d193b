"""The continual-learning loop: :class:`ContinualLearning` and :func:`run_continual`.

:class:`ContinualLearning` runs one work directory step by step (evaluate the start, then per
round plan, collect, fine-tune, evaluate and keep or not, then the baselines), saving its
:class:`~dpl_aug_env.continual.state.ContinualState` after every finished step; the fine-tunes
follow the starting checkpoint's own recipe (:func:`_fine_tune_recipe`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from dpl_aug_env._jsonio import json_ready
from dpl_aug_env._registration import DEFAULT_ENV_ID
from dpl_aug_env.continual.config import ContinualConfig
from dpl_aug_env.continual.report import _round_line
from dpl_aug_env.continual.rounds import (
    RoundPlan,
    _round_row,
    baseline_dataset_id,
    compare_rounds,
    demos_task_time,
    evaluate_at_speed,
    plan_next_round,
    round_dataset_id,
    round_kept,
    trained_demos,
    trained_episode_ids,
)
from dpl_aug_env.continual.state import ContinualState, _check_same_demos, _plan
from dpl_aug_env.rollout import check_workers

Source = tuple[list[str], Path | str | None]
"""Datasets a fine-tune reads: Minari ids and their datasets directory."""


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
        demos: str | Sequence[str] | None = None,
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
        self.demos_root, self.overwrite = demos_root, overwrite
        self.evaluation = {"workers": workers, "env_id": env_id}
        self.workers, self.env_id = workers, env_id
        self.start = time.perf_counter()
        self.work = Path(work_dir)
        self.work.mkdir(parents=True, exist_ok=True)
        self.datasets = self.work / "datasets"
        self.state_path = self.work / "state.json"
        self.initial = Path(initial) if initial is not None else default_checkpoint_path(env_id)
        self.initial_ckpt = load_checkpoint(self.initial)  # a clear error now, not later
        self.demos = _demos(demos, self.initial_ckpt.metadata, env_id)
        self.demo_ids = {d: trained_episode_ids(self.initial_ckpt.metadata, d) for d in self.demos}
        self.state = self._open_state()
        self.elapsed_before = self.state.wall_time_s
        self.demos_time = demos_task_time(self.demos, demos_root, self.demo_ids)
        recorded_ids = _recorded(self.demo_ids)
        _check_same_demos(
            self.state.to_json(), self.work, _recorded(self.demos), recorded_ids, self.demos_time
        )
        self.state.demos_task_time_s = self.demos_time
        self.state.demos_episodes = recorded_ids
        self.seeds = list(range(config.eval_seed, config.eval_seed + config.eval_episodes))
        self.recipe: Any = None

    def _open_state(self) -> ContinualState:
        """Return the state file's run if it has the same settings, else a new one."""
        settings = {
            "env_id": self.env_id,
            "config": self.config.to_dict(),
            "initial": str(self.initial),
            "demos": _recorded(self.demos),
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
            sources = [(list(self.demos), self.demos_root), (specs, self.datasets)]
        result, training = self.fine_tune(
            sources, plan.checkpoint, self.round_checkpoint(index), self.config.seed + index,
            {"continual_round": index, "speed": plan.speed},
        )  # fmt: skip
        self.log(
            f"round {index}: fine-tuned {training['epochs_run']} epochs in "
            f"{result.wall_time_s / 60:.1f} min (best epoch {training['best_epoch']})"
        )
        data = specs if self.config.data == "new" else [*self.demos, *specs]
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

    def downsampled_demos(self, index: int, factor: float) -> list[Any]:
        """Return the demonstrations downsampled by ``factor`` for round ``index``'s baseline.

        One downsampled dataset per dataset of the demonstrations, each cut to the episodes
        the starting checkpoint was trained on (all, if its metadata does not name them).
        """
        from dpl_aug_env.data.downsample import downsample

        parts = [None] if len(self.demos) == 1 else range(len(self.demos))
        sampled = []
        for part, source in zip(parts, self.demos, strict=True):
            ids = self.demo_ids[source]
            count = None if not ids else max(ids) + 1
            one = downsample(
                source, factor, self.demos_root, out_root=self.datasets,
                dataset_id=baseline_dataset_id(index, part), max_episodes=count,
            )  # fmt: skip
            if count is not None and one.episodes != count:
                raise ValueError(
                    f"{one.dataset_id} in {self.datasets} holds {one.episodes} episodes, not the "
                    f"{count} of {source} the starting checkpoint names: remove it to start again"
                )
            sampled.append(one)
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
        datasets = [one.dataset_id for one in sampled]
        result, training = self.fine_tune(
            [(datasets, sampled[0].root)], self.initial, ckpt_path,
            self.config.seed + index,
            {"continual_baseline_round": index, "downsample_factor": factor}, updates,
        )  # fmt: skip
        self.log(
            f"baseline {index}: fine-tuned on {', '.join(datasets)} for {training['epochs_run']} "
            f"epochs in {result.wall_time_s / 60:.1f} min"
        )
        row = self.evaluate(ckpt_path, 1.0, f"baseline {index}")
        baseline = {
            **_round_row(index, row, self.demos_time),
            "factor": factor,
            "checkpoint": str(ckpt_path),
            "dataset": _recorded(datasets),
            "training": {**training, "data": datasets},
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
    demos: str | Sequence[str] | None = None,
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
    demos : str or sequence of str, optional
        Dataset id(s) of the demonstrations: the mean task time of the episodes the starting
        checkpoint was trained on (all episodes if its metadata does not name them) is the
        speed-up's reference; ``data="all"`` trains on the whole datasets too, and the
        baseline on their downsampled copies. Default: the Minari datasets the starting
        checkpoint names as its training data (:func:`trained_demos`).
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


def _demos(
    demos: str | Sequence[str] | None, metadata: dict[str, Any], env_id: str
) -> tuple[str, ...]:
    """Return the run's demonstration datasets: ``demos``, or those the checkpoint names."""
    if demos is None:
        return trained_demos(metadata, env_id)
    ids = (demos,) if isinstance(demos, str) else tuple(demos)
    if not ids or not all(isinstance(i, str) and i for i in ids):
        raise ValueError(f"demos must be a dataset id or a non-empty list of them, got {demos!r}")
    return ids


def _recorded(by_dataset: Sequence[str] | dict[str, Any]) -> Any:
    """How the state file records the demonstrations' ids or episodes.

    For one dataset as before several could be given (its id, its episode list); for several,
    the list of ids or the dict by id.
    """
    if isinstance(by_dataset, dict):
        return next(iter(by_dataset.values())) if len(by_dataset) == 1 else by_dataset
    return by_dataset[0] if len(by_dataset) == 1 else list(by_dataset)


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
