"""The RL baseline study: train runs, evaluate them with and without MPC, plot, report.

A *run* is ``algo:smoother`` (``ppo:none``, ``ppo:mpc``, ``sac:none``, ``sac:mpc``): the algorithm
and the smoother between the agent's actions and the servo during training. Every trained agent
and a random policy are evaluated on the same held-out seeds under two execution conditions,
``linear`` (the env's own linear interpolation: without MPC) and ``mpc``.
"""

from __future__ import annotations

import json
import os
import platform
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from dpl_aug_env.provenance import stamp
from dpl_aug_env.rl.envs import REACH_GRASP_ID
from dpl_aug_env.rl.train import (
    ALGOS,
    agent_policy,
    evaluate_policy_motion,
    load_agent,
    plot_evaluation,
    plot_learning_curves,
    summary_table,
    train,
)


def parse_run(text: str) -> tuple[str, str | None, float | None]:
    """Parse ``algo:smoother[:minutes]``.

    ``"ppo:mpc"`` -> ``("ppo", "mpc", None)``; ``"sac:none:8"`` -> ``("sac", None, 8.0)`` (a
    training budget of 8 min for this run instead of the study's).
    """
    algo, _, rest = text.partition(":")
    smoother, _, minutes = rest.partition(":")
    if algo not in ALGOS:
        raise ValueError(f"run {text!r}: algorithm must be one of {ALGOS}")
    smoother = smoother or "none"
    try:
        budget = float(minutes) if minutes else None
    except ValueError:
        raise ValueError(f"run {text!r}: the budget must be a number of minutes") from None
    if budget is not None and not 0 < budget <= 30:
        raise ValueError(f"run {text!r}: the budget must be in (0, 30] min")
    return algo, None if smoother == "none" else smoother, budget


def run_name(algo: str, smoother: str | None) -> str:
    """Folder name of a run, e.g. ``ppo_mpc``."""
    return f"{algo}_{smoother or 'none'}"


def _load(path: Path) -> dict[str, Any]:
    return json.loads(path.read_text()) if path.exists() else {}


def _machine() -> dict[str, Any]:
    load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    return {
        "cpus": os.cpu_count(),
        "loadavg_1_5_15": list(load),
        "python": platform.python_version(),
    }


def _train_run(
    algo: str,
    smoother: str | None,
    folder: Path,
    minutes: float,
    total_timesteps: int,
    seed: int,
    speed: float,
    train_runs: bool,
    progress_bar: bool,
) -> dict[str, Any]:
    """Train one run (or resume it) unless it is done; return its ``train.json``.

    Raises
    ------
    ValueError
        If the run has no model and ``train_runs`` is False.
    """
    name = folder.name
    meta = _load(folder / "train.json")
    done = meta and (
        meta.get("wall_time_s_total", 0.0) >= 0.97 * minutes * 60
        or meta.get("timesteps", 0) >= total_timesteps
    )
    if train_runs and not done:
        print(f"[rl] training {name} for up to {minutes:g} min in all ...", flush=True)
        spent = meta.get("wall_time_s_total", 0.0) if meta else 0.0
        meta = train(
            algo,
            smoother,
            folder,
            total_timesteps=total_timesteps,
            time_budget_s=max(1.0, minutes * 60 - spent),
            seed=seed,
            speed=speed,
            progress_bar=progress_bar,
        )
    if not meta:
        raise ValueError(f"run {name} has no model in {folder}; train it first")
    meta["loadavg_after"] = list(os.getloadavg())
    print(
        f"[rl] {name}: {meta['timesteps']} steps in {meta['wall_time_s_total'] / 60:.1f} min",
        flush=True,
    )
    return meta


def _evaluate_runs(
    parsed: list[tuple[str, str | None, float | None]],
    runs_dir: Path,
    speed: float,
    episodes: int,
    eval_seed: int,
) -> list[dict[str, Any]]:
    """Return the evaluation rows: the random policy, then each run, under linear and mpc."""
    rows = []
    for smoother_eval in ("linear", "mpc"):
        start = time.perf_counter()
        row = evaluate_policy_motion(
            "random", smoother=smoother_eval, speed=speed, episodes=episodes, seed=eval_seed
        )
        rows.append({"label": "random", **row})
        print(
            f"[rl] random / {smoother_eval}: success {row['success_rate']:.2f} "
            f"({time.perf_counter() - start:.0f} s)",
            flush=True,
        )
    for algo, smoother, _ in parsed:
        name = run_name(algo, smoother)
        label = f"{algo.upper()} trained " + (
            f"with {smoother}" if smoother else "without smoother"
        )
        model = load_agent(runs_dir / name / "last.zip", algo)
        for smoother_eval in ("linear", "mpc"):
            row = evaluate_policy_motion(
                agent_policy(model),
                smoother=smoother_eval,
                speed=speed,
                episodes=episodes,
                seed=eval_seed,
            )
            rows.append({"label": label, "run": name, **row})
            print(
                f"[rl] {name} / {smoother_eval}: success {row['success_rate']:.2f}, "
                f"jerk {row['metrics_all']['mean_abs_jerk']:.1f}",
                flush=True,
            )
    return rows


def run_study(
    runs: Sequence[str] = ("ppo:none", "ppo:mpc"),
    runs_dir: str | Path = "runs/rl",
    results_dir: str | Path = "results/rl",
    budget_min: float = 12.0,
    total_timesteps: int = 300_000,
    episodes: int = 30,
    eval_seed: int = 10_000,
    seed: int = 0,
    speed: float = 1.0,
    train_runs: bool = True,
    progress_bar: bool = False,
) -> dict[str, Any]:
    """Train (or resume, or skip finished) each run, evaluate, plot, write the results.

    Parameters
    ----------
    runs : sequence of str
        ``algo:smoother[:minutes]`` specs, see :func:`parse_run`.
    runs_dir : str or Path
        Parent of the runs' folders (models, checkpoints, monitor logs).
    results_dir : str or Path
        Where ``rl_study.json``, ``rl_learning_curves.png`` and ``rl_evaluation.png`` go.
    budget_min : float
        Wall-clock training budget of a run without its own [min], over all its segments: a
        resumed run gets what is left; a run whose ``train.json`` says it has used the budget
        (or reached ``total_timesteps``) is not trained again.
    total_timesteps : int
        Step limit per run.
    episodes : int
        Evaluation episodes per policy and condition.
    eval_seed : int
        Seed of the first evaluation episode.
    seed : int
        Training seed.
    speed : float
        Speed multiplier, in training with a smoother and in evaluation.
    train_runs : bool
        False: only evaluate existing models.
    progress_bar : bool
        SB3's progress bar while training.

    Returns
    -------
    dict
        ``training`` (per run: steps, wall time), ``evaluation`` (rows of
        :func:`~dpl_aug_env.rl.train.evaluate_policy_motion` with ``label``), ``table`` (Markdown),
        ``machine`` (cores, load average at the end).
    """
    runs_dir, results_dir = Path(runs_dir), Path(results_dir)
    results_dir.mkdir(parents=True, exist_ok=True)
    out_json = results_dir / "rl_study.json"
    study = _load(out_json)
    study.setdefault("training", {})
    study["machine_start"] = _machine()
    parsed = [parse_run(r) for r in runs]
    for algo, smoother, run_budget in parsed:
        folder = runs_dir / run_name(algo, smoother)
        meta = _train_run(
            algo, smoother, folder, run_budget or budget_min, total_timesteps, seed, speed,
            train_runs, progress_bar,
        )  # fmt: skip
        study["training"][run_name(algo, smoother)] = meta
    rows = _evaluate_runs(parsed, runs_dir, speed, episodes, eval_seed)
    random_linear = rows[0]["success_rate"]
    plot = plot_learning_curves(
        {run_name(a, s): runs_dir / run_name(a, s) for a, s, _ in parsed},
        results_dir / "rl_learning_curves.png",
        random_success=random_linear,
    )
    study["evaluation_plot"] = str(plot_evaluation(rows, results_dir / "rl_evaluation.png"))
    study["evaluation"] = rows
    study["table"] = summary_table(rows)
    study["learning_curves"] = str(plot)
    study["machine_end"] = _machine()
    study["settings"] = {
        "runs": list(runs),
        "budget_min": budget_min,
        "total_timesteps": total_timesteps,
        "episodes": episodes,
        "eval_seed": eval_seed,
        "seed": seed,
        "speed": speed,
    }
    out_json.write_text(json.dumps(stamp(study, env_id=REACH_GRASP_ID), indent=2, default=float))
    print(study["table"])
    return study
