"""Train stable-baselines3 agents on the reach-and-grasp variant and evaluate them like Table I.

* :func:`train` runs PPO or SAC on state observations, with or without the MPC smoother between
  the agent's actions and the servo, within a wall-clock budget, checkpointing as it goes (a
  second call with the same ``out_dir`` resumes from the last checkpoint);
* :func:`evaluate_policy_motion` runs a policy (a trained agent, or random actions) through
  :class:`~dpl_aug_env.wrappers.SpeedSmoothingWrapper` and reports success and the motion metrics
  of Table I (mean |velocity|, |acceleration|, |jerk| of the measured joint angles at 5 ms);
* :func:`learning_curve` and :func:`plot_learning_curves` read the ``Monitor`` logs.

Hyperparameters (:data:`PPO_DEFAULTS`, :data:`SAC_DEFAULTS`) are stable-baselines3's defaults
except where noted: PPO's rollout is shorter (4 envs x 256 steps; SB3's default is 2048 per env)
so that a CPU budget of minutes still sees tens of updates, and ``gamma = 0.98`` for 5 s episodes;
SAC starts learning after 1000 steps (SB3: 100), keeps a 100k buffer (SB3: 1M) and uses PPO's
network size (64 x 64) and a batch of 128, so that one gradient step per env step fits the budget.
"""

from __future__ import annotations

import csv
import json
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from dpl_aug_env.metrics import motion_metrics
from dpl_aug_env.provenance import stamp
from dpl_aug_env.rl.envs import REACH_GRASP_ID, REACH_GRASP_STEPS
from dpl_aug_env.robot import N_ARM_JOINTS, PAPER_MPC_JOINTS
from dpl_aug_env.rollout import EpisodeObserver, Transition, run_episode
from dpl_aug_env.wrappers import stack_tick_logs

ALGOS = ("ppo", "sac")

PPO_DEFAULTS: dict[str, Any] = {
    "n_steps": 256,
    "batch_size": 64,
    "n_epochs": 10,
    "learning_rate": 3e-4,
    "gamma": 0.98,
    "gae_lambda": 0.95,
    "clip_range": 0.2,
    "ent_coef": 0.0,
}
"""PPO settings (SB3 defaults except ``n_steps`` and ``gamma``)."""

SAC_DEFAULTS: dict[str, Any] = {
    "learning_rate": 3e-4,
    "buffer_size": 100_000,
    "learning_starts": 1000,
    "batch_size": 128,
    "gamma": 0.98,
    "train_freq": 1,
    "gradient_steps": 1,
    "policy_kwargs": {"net_arch": [64, 64]},
}
"""SAC settings (SB3 defaults except ``buffer_size``, ``learning_starts``, ``gamma``, a batch of
128 (SB3: 256) and 64 x 64 networks (SB3's SAC: 256 x 256; PPO's default is 64 x 64): one
gradient step of SB3's default size costs tens of ms on one shared core."""

MONITOR_KEYWORDS = ("is_success",)


def env_kwargs_for(smoother: str | None, speed: float = 1.0) -> dict[str, Any]:
    """``gym.make`` keyword arguments of the variant with an optional smoother on the actions."""
    return {"smoother": smoother, "speed": speed} if smoother else {}


def _algo_class(algo: str) -> Any:
    from stable_baselines3 import PPO, SAC

    if algo not in ALGOS:
        raise ValueError(f"algo must be one of {ALGOS}, got {algo!r}")
    return {"ppo": PPO, "sac": SAC}[algo]


def train(
    algo: str = "ppo",
    smoother: str | None = None,
    out_dir: str | Path = "runs/rl",
    total_timesteps: int = 200_000,
    time_budget_s: float = 25 * 60,
    seed: int = 0,
    n_envs: int | None = None,
    speed: float = 1.0,
    checkpoint_every: int = 10_000,
    hyperparameters: dict[str, Any] | None = None,
    progress_bar: bool = False,
) -> dict[str, Any]:
    """Train an SB3 agent on ``dpl_aug_env/GarmentReachGrasp-v0`` (state observations).

    Parameters
    ----------
    algo : {"ppo", "sac"}
        The algorithm; the policy is ``MultiInputPolicy`` (the observation is a Dict).
    smoother : str, optional
        ``"mpc"`` (or another smoother name) puts that smoother between the agent's actions and
        the servo during training; None trains on the env's linear interpolation.
    out_dir : str or Path
        Where ``monitor/`` (episode logs), ``checkpoints/``, ``last.zip`` (and for SAC
        ``replay_buffer.pkl``) and ``train.json`` go. If ``last.zip`` exists, training resumes
        from it and counts on from its timesteps.
    total_timesteps : int
        Stop after this many env steps in total (over all envs, resumed runs included).
    time_budget_s : float
        Stop after this much wall-clock time of this call [s].
    seed : int
        Seed of the agent and of the vector env (env ``i`` is seeded ``seed + i``).
    n_envs : int, optional
        Environments stepped in one process (``DummyVecEnv``); default 4 for PPO, 1 for SAC.
    speed : float
        Speed multiplier of the smoothing wrapper.
    checkpoint_every : int
        Save a checkpoint every this many env steps (over all envs).
    hyperparameters : dict, optional
        Overrides of :data:`PPO_DEFAULTS` / :data:`SAC_DEFAULTS`.
    progress_bar : bool
        Show SB3's progress bar.

    Returns
    -------
    dict
        ``algo``, ``smoother``, ``timesteps`` (total), ``wall_time_s`` (this call),
        ``model_path`` and the hyperparameters; also written to ``out_dir/train.json``.
    """
    import torch
    from stable_baselines3.common.callbacks import BaseCallback, CallbackList, CheckpointCallback

    torch.set_num_threads(1)
    _algo_class(algo)  # an unknown algo is refused before anything is written
    out = Path(out_dir)
    (out / "monitor").mkdir(parents=True, exist_ok=True)
    n_envs = n_envs or (4 if algo == "ppo" else 1)
    params = dict(PPO_DEFAULTS if algo == "ppo" else SAC_DEFAULTS)
    params.update(hyperparameters or {})
    last = out / "last.zip"
    resumed = last.exists()
    vec_env = _make_vec_env(out, n_envs, seed, smoother, speed)
    model = _load_or_make_model(algo, out, vec_env, seed, params)

    start = time.perf_counter()

    class _Budget(BaseCallback):
        """Stop when the wall-clock budget or the total step count is used up."""

        def _on_step(self) -> bool:
            return (
                time.perf_counter() - start < time_budget_s
                and self.model.num_timesteps < total_timesteps
            )

    checkpoints = CheckpointCallback(
        save_freq=max(1, checkpoint_every // n_envs),
        save_path=str(out / "checkpoints"),
        name_prefix=algo,
        save_replay_buffer=False,
    )
    remaining = max(0, total_timesteps - model.num_timesteps)
    if remaining:
        model.learn(
            remaining,
            callback=CallbackList([checkpoints, _Budget()]),
            reset_num_timesteps=not resumed,
            progress_bar=progress_bar,
        )
    wall = time.perf_counter() - start
    model.save(last)
    if algo == "sac":
        model.save_replay_buffer(out / "replay_buffer.pkl")
    vec_env.close()
    record = {
        "algo": algo,
        "smoother": smoother,
        "speed": speed,
        "seed": seed,
        "n_envs": n_envs,
        "timesteps": int(model.num_timesteps),
        "wall_time_s": wall,
        "resumed": resumed,
        "model_path": str(last),
        "hyperparameters": params,
        "torch_threads": torch.get_num_threads(),
    }
    return _write_record(out, record)


def _make_vec_env(out: Path, n_envs: int, seed: int, smoother: str | None, speed: float) -> Any:
    """Return the run segment's vector env, logging to its own monitor folder.

    Each call of :func:`train` is a segment: ``make_vec_env`` names its files by rank, so each
    segment gets ``monitor/segNNN`` and its own seeds (``seed + 1000 * segment``).
    """
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv

    segment = len(list((out / "monitor").glob("seg*")))
    return make_vec_env(
        REACH_GRASP_ID,
        n_envs=n_envs,
        seed=seed + 1000 * segment,
        env_kwargs=env_kwargs_for(smoother, speed),
        monitor_dir=str(out / "monitor" / f"seg{segment:03d}"),
        monitor_kwargs={"info_keywords": MONITOR_KEYWORDS},
        vec_env_cls=DummyVecEnv,
    )


def _load_or_make_model(
    algo: str, out: Path, vec_env: Any, seed: int, params: dict[str, Any]
) -> Any:
    """Return the agent of ``out/last.zip`` (with SAC's replay buffer), or a new one."""
    cls = _algo_class(algo)
    last = out / "last.zip"
    if not last.exists():
        return cls("MultiInputPolicy", vec_env, seed=seed, device="cpu", verbose=0, **params)
    model = cls.load(last, env=vec_env, device="cpu")
    buffer = out / "replay_buffer.pkl"
    if algo == "sac" and buffer.exists():
        model.load_replay_buffer(buffer)
    return model


def _write_record(out: Path, record: dict[str, Any]) -> dict[str, Any]:
    """Add the wall time of the earlier segments and write ``out/train.json``; return it."""
    resumed = record["resumed"]
    previous = out / "train.json"
    if resumed and previous.exists():
        record["wall_time_s_previous"] = json.loads(previous.read_text()).get(
            "wall_time_s_total", 0.0
        )
    record["wall_time_s_total"] = record["wall_time_s"] + record.get("wall_time_s_previous", 0.0)
    previous.write_text(json.dumps(stamp(record, env_id=REACH_GRASP_ID), indent=2))
    return record


def load_agent(path: str | Path, algo: str | None = None) -> Any:
    """Load a saved SB3 agent (``algo`` guessed from ``train.json`` beside it, else the name)."""
    path = Path(path)
    if algo is None:
        meta = path.parent / "train.json"
        if meta.exists():
            algo = json.loads(meta.read_text())["algo"]
        else:
            algo = "sac" if "sac" in path.name.lower() else "ppo"
    return _algo_class(algo).load(path, device="cpu")


def agent_policy(model: Any, deterministic: bool = True) -> Callable[[Any], np.ndarray]:
    """Wrap an SB3 model as ``policy(obs) -> action``."""

    def act(obs: Any) -> np.ndarray:
        action, _ = model.predict(obs, deterministic=deterministic)
        return action

    return act


def random_policy(action_space: gym.spaces.Box, seed: int = 0) -> Callable[[Any], np.ndarray]:
    """Uniform random actions in ``action_space``, from their own seeded generator."""
    rng = np.random.default_rng(seed)

    def act(obs: Any) -> np.ndarray:
        return rng.uniform(action_space.low, action_space.high).astype(np.float32)

    return act


class _TickLogs(EpisodeObserver):
    """Keeps each step's dense tick log."""

    def __init__(self) -> None:
        self.logs: list[dict[str, np.ndarray]] = []

    def on_step(self, env: gym.Env, transition: Transition) -> None:
        self.logs.append(transition.info["ticks"])


MOTION_KEYS = ("mean_abs_vel", "mean_abs_acc", "mean_abs_jerk", "peak_abs_jerk", "sparc")
"""Motion metrics reported by :func:`evaluate_policy_motion` (:mod:`dpl_aug_env.metrics`)."""


def _motion_row(env: gym.Env, act: Callable[[Any], np.ndarray], seed: int) -> dict[str, Any]:
    """Run one episode; return its outcome and :data:`MOTION_KEYS` over all and the MPC joints."""
    ticks = _TickLogs()
    outcome = run_episode(env, act, seed, max_steps=REACH_GRASP_STEPS, observers=[ticks])
    position = stack_tick_logs(ticks.logs)["position"]
    dt = env.unwrapped.config.control_period
    every = motion_metrics(position, dt)
    mpc = motion_metrics(position, dt, joints=PAPER_MPC_JOINTS)
    return {
        "seed": seed,
        "success": outcome.success,
        "return": outcome.episode_return,
        "steps": len(ticks.logs),
        "task_time_s": outcome.task_time_s,
        "all": {k: getattr(every, k) for k in MOTION_KEYS},
        "mpc_joints": {k: getattr(mpc, k) for k in MOTION_KEYS},
    }


def evaluate_policy_motion(
    policy: Callable[[Any], np.ndarray] | str,
    smoother: str = "mpc",
    speed: float = 1.0,
    episodes: int = 20,
    seed: int = 10_000,
    smoother_options: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Run a policy on the variant through ``SpeedSmoothingWrapper`` and measure it like Table I.

    Parameters
    ----------
    policy : callable or "random"
        ``policy(obs) -> action`` (4-D Cartesian action in [-1, 1]); ``"random"``: uniform
        random actions seeded with ``seed``.
    smoother : str
        ``"linear"`` is the condition *without* MPC: it executes a step exactly like the env's
        own ``step`` (linear interpolation of the targets at the control period) and logs the
        ticks; ``"mpc"`` is *with* MPC.
    speed : float
        Speed multiplier.
    episodes : int
        Episodes, seeded ``seed, seed + 1, ...`` (the same start states in every condition).
    seed : int
        Seed of the first episode (kept apart from the training seeds).
    smoother_options : dict, optional
        Options of the smoother.

    Returns
    -------
    dict
        ``success_rate``, ``mean_return``, ``mean_steps``; ``metrics_all`` and
        ``metrics_mpc_joints`` (means over episodes of ``mean_abs_vel`` [rad/s],
        ``mean_abs_acc`` [rad/s^2], ``mean_abs_jerk`` [rad/s^3], ``peak_abs_jerk``, ``sparc``,
        over all 8 joints and over the paper's MPC joints 0-4); ``task_time_s`` (mean over
        successful episodes, simulated [s]); ``episodes`` (per-episode figures); ``wall_time_s``.

    Notes
    -----
    The motion window is the whole episode (until success or the 50-step limit); metrics are on
    the measured joint angles every 5 ms (``info["ticks"]["position"]``).
    """
    env = gym.make(
        REACH_GRASP_ID, smoother=smoother, speed=speed, smoother_options=smoother_options or {}
    )
    act = random_policy(env.action_space, seed) if policy == "random" else policy
    assert callable(act)
    keys = MOTION_KEYS
    start = time.perf_counter()
    rows = [_motion_row(env, act, seed + i) for i in range(episodes)]
    env.close()
    successes = [r["task_time_s"] for r in rows if r["success"]]
    return {
        "smoother": smoother,
        "speed": speed,
        "episodes": len(rows),
        "success_rate": float(np.mean([r["success"] for r in rows])),
        "mean_return": float(np.mean([r["return"] for r in rows])),
        "mean_steps": float(np.mean([r["steps"] for r in rows])),
        "task_time_s": float(np.mean(successes)) if successes else None,
        "metrics_all": {k: float(np.mean([r["all"][k] for r in rows])) for k in keys},
        "metrics_mpc_joints": {k: float(np.mean([r["mpc_joints"][k] for r in rows])) for k in keys},
        "metric_joints": {"all": list(range(N_ARM_JOINTS)), "mpc_joints": list(PAPER_MPC_JOINTS)},
        "per_episode": rows,
        "wall_time_s": time.perf_counter() - start,
    }


def _trailing_mean(values: np.ndarray, window: int) -> np.ndarray:
    """Mean of the last ``window`` values at each index (fewer at the start)."""
    cumulative = np.concatenate([[0.0], np.cumsum(values)])
    index = np.arange(1, len(values) + 1)
    lower = np.maximum(0, index - window)
    return (cumulative[index] - cumulative[lower]) / (index - lower)


def learning_curve(run_dir: str | Path, window: int = 50) -> dict[str, np.ndarray]:
    """Episode returns and success against env steps from a run's ``Monitor`` logs.

    Parameters
    ----------
    run_dir : str or Path
        A :func:`train` output directory.
    window : int
        Episodes in the moving average.

    Returns
    -------
    dict of numpy.ndarray
        ``timesteps`` (cumulative env steps at each episode's end, in wall-clock order),
        ``return``, ``success`` (raw per episode) and their moving averages ``return_avg``,
        ``success_avg``; ``wall_time_s`` of training at each episode's end (segments of a
        resumed run follow each other).
    """
    segments = sorted((Path(run_dir) / "monitor").glob("seg*"))
    rows: list[tuple[float, float, float, float]] = []  # (t, r, l, is_success)
    offset = 0.0
    for segment in segments:
        part = []
        for file in sorted(segment.glob("*.monitor.csv")):
            with file.open() as handle:
                handle.readline()  # the JSON header line of SB3's Monitor
                for record in csv.DictReader(handle):
                    success = record.get("is_success", "False") in ("True", "1", "1.0")
                    part.append(
                        (float(record["t"]), float(record["r"]), float(record["l"]), float(success))
                    )
        part.sort()
        rows.extend((t + offset, r, n, ok) for t, r, n, ok in part)
        if part:
            offset += part[-1][0]  # wall time runs on across resumed segments
    if not rows:
        raise ValueError(f"no finished episodes in {run_dir}/monitor")
    data = np.asarray(rows)
    returns, success = data[:, 1], data[:, 3]
    kernel = max(1, min(window, len(rows)))
    return {
        "timesteps": np.cumsum(data[:, 2]).astype(int),
        "return": returns,
        "success": success,
        "return_avg": _trailing_mean(returns, kernel),
        "success_avg": _trailing_mean(success, kernel),
        "wall_time_s": data[:, 0],
    }


def plot_learning_curves(
    runs: dict[str, str | Path],
    path: str | Path,
    random_success: float | None = None,
    window: int = 50,
) -> Path:
    """Plot success rate and return against env steps for several runs into a PNG.

    Parameters
    ----------
    runs : dict of str to path
        Label -> :func:`train` output directory.
    path : str or Path
        The PNG to write.
    random_success : float, optional
        Success rate of the random policy, drawn as a horizontal line.
    window : int
        Episodes in the moving average.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_success, ax_return) = plt.subplots(1, 2, figsize=(11, 4))
    for label, run_dir in runs.items():
        curve = learning_curve(run_dir, window)
        ax_success.plot(curve["timesteps"], curve["success_avg"], label=label)
        ax_return.plot(curve["timesteps"], curve["return_avg"], label=label)
    if random_success is not None:
        ax_success.axhline(random_success, color="grey", ls="--", label="random policy")
    ax_success.set(xlabel="env steps", ylabel=f"success rate ({window}-episode mean)", ylim=(0, 1))
    ax_return.set(xlabel="env steps", ylabel=f"episode return ({window}-episode mean)")
    ax_success.legend(loc="upper left", fontsize=8)
    ax_success.set_title("GarmentReachGrasp-v0: training episodes")
    ax_return.set_title("return")
    for ax in (ax_success, ax_return):
        ax.grid(alpha=0.3)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_evaluation(rows: Sequence[dict[str, Any]], path: str | Path) -> Path:
    """Bar charts of success rate and mean |jerk| per policy, without and with MPC.

    Parameters
    ----------
    rows : sequence of dict
        Rows of :func:`evaluate_policy_motion` with a ``label``, each policy under the
        ``linear`` and the ``mpc`` condition.
    path : str or Path
        The PNG to write.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = list(dict.fromkeys(row["label"] for row in rows))
    fig, (ax_success, ax_jerk) = plt.subplots(1, 2, figsize=(11, 4))
    width = 0.38
    for k, (smoother, name) in enumerate((("linear", "without MPC (linear)"), ("mpc", "MPC"))):
        chosen = {row["label"]: row for row in rows if row["smoother"] == smoother}
        x = np.arange(len(labels)) + (k - 0.5) * width
        success = [chosen[label]["success_rate"] if label in chosen else np.nan for label in labels]
        jerk = [
            chosen[label]["metrics_all"]["mean_abs_jerk"] if label in chosen else np.nan
            for label in labels
        ]
        ax_success.bar(x, success, width, label=name)
        ax_jerk.bar(x, jerk, width, label=name)
    for ax, ylabel in ((ax_success, "success rate"), (ax_jerk, "mean |jerk| [rad/s³], 8 joints")):
        ax.set_xticks(np.arange(len(labels)), labels, rotation=20, ha="right", fontsize=8)
        ax.set_ylabel(ylabel)
        ax.grid(axis="y", alpha=0.3)
    ax_success.set_ylim(0, 1)
    ax_success.legend(fontsize=8)
    ax_success.set_title("GarmentReachGrasp-v0, 30 held-out seeds")
    ax_jerk.set_title("executed joint motion (5 ms samples)")
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def summary_table(rows: Sequence[dict[str, Any]]) -> str:
    """Format evaluation rows (``label`` + :func:`evaluate_policy_motion`) as Markdown."""
    lines = [
        "| policy | smoother | success | mean abs vel [rad/s] | mean abs acc [rad/s²] "
        "| mean abs jerk [rad/s³] | jerk, joints 1-5 [rad/s³] | steps |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        m, p = row["metrics_all"], row["metrics_mpc_joints"]
        lines.append(
            f"| {row['label']} | {row['smoother']} {row['speed']:g}x | {row['success_rate']:.2f} "
            f"| {m['mean_abs_vel']:.3f} | {m['mean_abs_acc']:.3f} | {m['mean_abs_jerk']:.2f} "
            f"| {p['mean_abs_jerk']:.2f} | {row['mean_steps']:.1f} |"
        )
    return "\n".join(lines)
