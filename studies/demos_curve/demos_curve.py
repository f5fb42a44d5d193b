"""Success against the number of demonstrations: one SARNN per count, each evaluated on fresh seeds.

For every count n (ascending), :func:`run_demos_curve` trains a SARNN on each dataset's first n
episodes (:func:`~dpl_aug_env.data.load_sequences`'s ``max_episodes``: the whole dataset's split
cut to them, so the training and the validation sets nest across counts) with one training
recipe, then evaluates it on the same unseen seeds under each requested pixel mode
(``live``, and ``frozen`` / ``shuffled`` to show how much of the success needs the camera). The
open-loop replay of one demonstration is evaluated once on the same seeds, as the floor a
visuomotor policy has to clear.

Every piece is resumable, so the curve can be built over several sessions: training resumes from
its per-epoch state (``train_sarnn(..., resume=True)``), and an evaluation is reused when its JSON
beside the checkpoint names the same checkpoint bytes, env, seeds and pixel mode.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable, Sequence
from functools import partial
from pathlib import Path
from typing import Any

from dpl_aug_env._jsonio import write_json

CURVE_FORMAT = "dpl_aug_env.demos_curve"


def checkpoint_digest(path: str | Path) -> str:
    """Return the SHA-256 of a checkpoint file's bytes (16 hex digits)."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]


def _evaluation(
    out_dir: Path,
    name: str,
    settings: dict[str, Any],
    run: Callable[[], Any],
) -> dict[str, Any]:
    """Return the stored evaluation ``name`` when its settings match, else run and store it."""
    path = out_dir / f"{name}.eval.json"
    if path.is_file():
        try:
            stored = json.loads(path.read_text())
        except json.JSONDecodeError:
            stored = None
        if isinstance(stored, dict) and stored.get("curve_settings") == settings:
            return stored
    result = run().to_json()
    result["curve_settings"] = settings
    write_json(path, result)
    return result


def _check_trained_as_asked(
    checkpoint: Path, meta: dict[str, Any], config: Any, train: list[Any], val: list[Any]
) -> None:
    """Refuse a finished checkpoint of another recipe or other episodes than the ones asked for."""
    ignore = {"time_limit_s"}
    theirs = {k: v for k, v in (meta.get("train_config") or {}).items() if k not in ignore}
    ours = json.loads(json.dumps({k: v for k, v in config.to_dict().items() if k not in ignore}))
    theirs = json.loads(json.dumps(theirs))
    episodes_now = ([ep.name for ep in train], [ep.name for ep in val])
    episodes_then = (meta.get("train_episodes"), meta.get("val_episodes"))
    if theirs != ours or [list(e or []) for e in episodes_then] != [list(e) for e in episodes_now]:
        differ = sorted(k for k in set(theirs) | set(ours) if theirs.get(k) != ours.get(k))
        what = f"settings {differ}" if differ else "other episodes"
        raise ValueError(
            f"{checkpoint} was trained with another recipe or data ({what}); delete it (and "
            "its .eval.json files) or choose another out_dir"
        )


def _point(result: dict[str, Any]) -> dict[str, Any]:
    successes = sum(bool(e["success"]) for e in result["per_episode"])
    return {
        "success_rate": result["success_rate"],
        "success_ci95": result["success_ci95"],
        "successes": successes,
        "episodes": result["episodes"],
        "episodes_without_arm_washer_contact": result.get("episodes_without_arm_washer_contact"),
    }


def run_demos_curve(
    data: Sequence[str],
    counts: Sequence[int],
    out_dir: str | Path,
    train_config: Any,
    *,
    root: str | None = None,
    env_id: str | None = None,
    episodes: int = 100,
    first_seed: int = 0,
    workers: int = 1,
    pixels: Sequence[str] = ("live",),
    replay: bool = True,
    max_steps: int | None = None,
    progress: bool = True,
    command: str | None = None,
    model_overrides: dict[str, Any] | None = None,
    attention_init: str | Path | None = None,
) -> dict[str, Any]:
    """Train one SARNN per demonstration count and evaluate each; return the curve.

    Parameters
    ----------
    data : sequence of str
        Minari dataset ids of demonstrations (under ``root``).
    counts : sequence of int
        Numbers of demonstrations per dataset, e.g. (20, 40, 80); each at most the episodes of
        the smallest dataset.
    out_dir : path
        Where the checkpoints ``sarnn_<n>demos.pt`` (with their loss curves and resume
        states) and the evaluations ``*.eval.json`` go.
    train_config : TrainConfig
        One recipe for every count (its ``val_fraction`` and ``seed`` also split the data).
    root : str, optional
        Minari datasets directory.
    env_id : str, optional
        The env of the evaluations; default: the env the datasets were recorded on. The
        evaluations use the datasets' recorded ``gym.make`` arguments (image size, garment
        resolution), which must then agree.
    episodes, first_seed : int
        Evaluation seeds ``first_seed .. first_seed + episodes - 1`` (keep them apart from the
        demonstrations' seeds).
    workers : int
        Processes running evaluation episodes.
    pixels : sequence of str
        Pixel modes each checkpoint is evaluated under (:data:`dpl_aug_env.rollout.PIXEL_MODES`).
    replay : bool
        Also evaluate the open-loop replay baseline on the same seeds.
    max_steps : int, optional
        Policy steps per evaluation episode at most (default: the env's limit).
    progress : bool
        Progress bars.
    command : str, optional
        The command line, for the record.
    model_overrides : dict, optional
        Fields of :class:`~dpl_aug_env.policies.sarnn.SARNNConfig` for every fresh model (e.g.
        ``{"heatmap_size": 0.02}``); joints and image size come from the data.
    attention_init : path, optional
        Every count's model starts with this checkpoint's position encoder (and its
        architecture, changed by ``model_overrides`` outside the encoder's fields:
        :func:`~dpl_aug_env.policies.train.config_around_encoder`):
        :func:`~dpl_aug_env.policies.train.train_sarnn`'s ``attention_init``.

    Returns
    -------
    dict
        ``format``, ``env_id``, ``data``, ``counts``, ``seeds`` [first, last], ``pixels``,
        ``train_config``, ``points`` (per count: ``demos``, ``checkpoint``, ``train_episodes``,
        ``val_episodes``, ``train_frames``, ``best_epoch``, ``epochs_run``, ``train_wall_s``,
        and per pixel mode ``success_rate``, ``success_ci95``, ``successes``, ``episodes``),
        ``replay`` (the same figures, or None), ``complete`` (False when a training stopped
        at its time limit: the curve ends before that count; rerun to continue), ``command``.

    Raises
    ------
    ValueError
        Bad counts or pixel modes, datasets of several envs without ``env_id``, or datasets too
        small for a count.
    """
    from dpl_aug_env.data import load_training_episodes, open_dataset
    from dpl_aug_env.evaluation import evaluate
    from dpl_aug_env.policies.checkpoint import load_checkpoint
    from dpl_aug_env.policies.train import (
        config_around_encoder,
        fresh_model_config,
        resume_state_path,
        train_sarnn,
    )
    from dpl_aug_env.rollout import PIXEL_MODES

    asked_attention = str(attention_init) if attention_init is not None else None
    attention_config = load_checkpoint(attention_init).model_config if attention_init else None
    if attention_config is not None:
        attention_config = config_around_encoder(attention_config, **(model_overrides or {}))
    counts = [int(n) for n in counts]
    if not counts or any(n < 1 for n in counts) or len(set(counts)) != len(counts):
        raise ValueError(f"counts must be distinct ints >= 1, got {counts!r}")
    unknown = [p for p in pixels if p not in PIXEL_MODES]
    if unknown or not pixels:
        raise ValueError(f"pixels must be among {PIXEL_MODES}, got {list(pixels)!r}")
    for dataset_id in data:
        total = open_dataset(dataset_id, root).total_episodes
        if max(counts) > total:
            raise ValueError(
                f"dataset {dataset_id!r} holds {total} episodes, fewer than the count {max(counts)}"
            )
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    seeds = {"first_seed": first_seed, "episodes": episodes}
    points = []
    recorded_env: str | None = env_id
    recorded_kwargs: dict[str, Any] = {}
    complete = True

    def _settings() -> dict[str, Any]:
        """Return what an evaluation's stored JSON must match to be reused."""
        return {"env_id": recorded_env, "env_kwargs": recorded_kwargs, **seeds,
                "max_steps": max_steps}  # fmt: skip

    def _options() -> dict[str, Any]:
        """Return the :func:`~dpl_aug_env.evaluation.evaluate` options all evaluations share."""
        return {"episodes": episodes, "first_seed": first_seed, "workers": workers,
                "env_id": recorded_env, "env_kwargs": recorded_kwargs, "max_steps": max_steps,
                "progress": progress}  # fmt: skip

    for n in sorted(counts):
        train, val, summary = load_training_episodes(
            list(data), root, train_config.val_fraction, train_config.seed, max_episodes=n
        )
        env_ids = set(summary.get("env_ids") or ())
        if env_id is None:
            if len(env_ids) != 1:
                raise ValueError(
                    f"the datasets were recorded on {sorted(env_ids)}: pass env_id to choose the "
                    "env of the evaluations"
                )
            recorded_env = next(iter(env_ids))
        kwargs_seen = {json.dumps(k, sort_keys=True) for k in summary.get("env_kwargs") or ()}
        if len(kwargs_seen) > 1:
            raise ValueError(f"the datasets were recorded with different env kwargs: {kwargs_seen}")
        recorded_kwargs = json.loads(kwargs_seen.pop()) if kwargs_seen else {}
        recorded_kwargs.pop("obs_mode", None)  # each evaluation picks what its policy sees
        checkpoint = out / f"sarnn_{n}demos.pt"
        model_config = (
            attention_config
            if attention_config is not None
            else fresh_model_config(train, **(model_overrides or {}))
        )
        if not checkpoint.is_file() or resume_state_path(checkpoint).is_file():
            train_sarnn(
                train,
                train_config,
                val_episodes=val,
                model_config=model_config,
                attention_init=attention_init,
                out=checkpoint,
                resume=True,
                progress=progress,
                metadata={
                    "data": summary,
                    "env_id": next(iter(env_ids)) if len(env_ids) == 1 else None,
                    "demos_curve_count": n,
                    "command": command,
                },
            )
        if resume_state_path(checkpoint).is_file():
            complete = False  # stopped at its time limit
            break
        trained = load_checkpoint(checkpoint)
        meta = trained.metadata
        _check_trained_as_asked(checkpoint, meta, train_config, train, val)
        asked = attention_config or model_config
        if trained.model_config != asked:
            raise ValueError(
                f"{checkpoint} has another architecture ({trained.model_config}) than asked "
                f"({asked}); delete it (and its .eval.json files) or choose another out_dir"
            )
        if meta.get("attention_init") != asked_attention:
            raise ValueError(
                f"{checkpoint} was trained with attention_init {meta.get('attention_init')!r}, "
                f"not {asked_attention!r}; delete it (and its .eval.json files) or choose "
                "another out_dir"
            )
        digest = checkpoint_digest(checkpoint)
        point: dict[str, Any] = {
            "demos": n,
            "checkpoint": str(checkpoint),
            "train_episodes": len(meta["train_episodes"]),
            "val_episodes": len(meta["val_episodes"]),
            "train_frames": meta["train_frames"],
            "best_epoch": meta["best_epoch"],
            "epochs_run": meta["epochs_run"],
            "train_wall_s": meta["wall_time_s"],
        }
        for mode in pixels:
            settings = {**_settings(), "pixels": mode, "checkpoint": digest}
            run_sarnn = partial(
                evaluate, "sarnn", checkpoint=str(checkpoint), pixels=mode, **_options()
            )
            point[mode] = _point(_evaluation(out, f"sarnn_{n}demos.{mode}", settings, run_sarnn))
        points.append(point)
    replay_point = None
    if replay and complete:
        run_replay = partial(evaluate, "replay", **_options())
        settings = {**_settings(), "policy": "replay"}
        replay_point = _point(_evaluation(out, "replay", settings, run_replay))
    return {
        "format": CURVE_FORMAT,
        "env_id": recorded_env,
        "data": list(data),
        "counts": sorted(counts),
        "seeds": [first_seed, first_seed + episodes - 1],
        "pixels": list(pixels),
        "train_config": train_config.to_dict(),
        "points": points,
        "replay": replay_point,
        "complete": complete,
        "command": command,
    }


def plot_demos_curve(curve: dict[str, Any], path: str | Path) -> Path:
    """Draw success rate (with its 95 % interval) against the number of demonstrations.

    One line per pixel mode; the replay baseline as a dashed line with its interval shaded.
    """
    from dpl_aug_env.plots import _pyplot, _save

    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.0, 4.0))
    counts = [p["demos"] for p in curve["points"]]
    for mode in curve["pixels"]:
        rates = [100 * p[mode]["success_rate"] for p in curve["points"]]
        intervals = [[100 * v for v in p[mode]["success_ci95"]] for p in curve["points"]]
        yerr = [
            [r - lo for r, (lo, _) in zip(rates, intervals, strict=True)],
            [hi - r for r, (_, hi) in zip(rates, intervals, strict=True)],
        ]
        ax.errorbar(counts, rates, yerr=yerr, marker="o", capsize=4, label=f"SARNN, {mode} camera")
    replay = curve.get("replay")
    if replay:
        lo, hi = (100 * v for v in replay["success_ci95"])
        ax.axhline(100 * replay["success_rate"], color="0.4", linestyle="--",
                   label="open-loop replay of one demonstration")  # fmt: skip
        ax.axhspan(lo, hi, color="0.85", zorder=0)
    first, last = curve["seeds"]
    ax.set(
        xlabel="demonstrations",
        ylabel="success [%]",
        ylim=(0, 100),
        xticks=counts,
        title=f"{curve['env_id']}, seeds {first}-{last} (95 % Wilson intervals)",
    )
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    return _save(fig, plt, path)


__all__ = ["CURVE_FORMAT", "checkpoint_digest", "plot_demos_curve", "run_demos_curve"]
