"""The main job (``dpl-aug demo``): the paper's result in a few minutes with the packaged policy.

1. A short Table I with the packaged SARNN: {linear, mpc} x {1x, 2x} on the same seeds
   (:func:`dpl_aug_env.table1.run_table1`, the playback's preview as the MPC's reference).
2. Figures 4 and 5 of those runs.
3. A video of the policy at 2x through the MPC, scene camera beside the head camera with the
   policy's attention points (:func:`dpl_aug_env.video.record_rollout`).

Everything goes under one output folder; the table is returned as Markdown.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from dpl_aug_env._jsonio import write_json
from dpl_aug_env._registration import DEFAULT_ENV_ID
from dpl_aug_env.playback import Playback
from dpl_aug_env.policies.factory import NamedPolicy
from dpl_aug_env.policies.identity import resolve_checkpoint
from dpl_aug_env.rollout import check_workers

FAST_STEPS = 20
"""Policy steps per episode in the fast mode (a smoke run: no task is finished)."""

DEMO_PLAYBACK = Playback(speed=2.0, smoother="mpc", preview=5)
"""The demo's MPC at 2x (``dpl-aug demo`` passes its ``--preview``, by default
:data:`~dpl_aug_env.playback.MPC_PREVIEW`)."""


def run_demo(
    out: str | Path = "out/demo",
    episodes: int = 5,
    first_seed: int = 0,
    checkpoint: str | None = None,
    fast: bool = False,
    progress: bool = True,
    *,
    workers: int = 1,
    env_id: str = DEFAULT_ENV_ID,
    playback: Playback = DEMO_PLAYBACK,
) -> dict[str, Any]:
    """Run the demo; return where its files are and its figures.

    Parameters
    ----------
    out : path
        Output folder (created).
    episodes : int
        Seeds per condition (``first_seed ..``); the fast mode uses 1.
    first_seed : int
        First seed.
    checkpoint : str, optional
        SARNN weights (default: the packaged checkpoint).
    fast : bool
        One episode of :data:`FAST_STEPS` steps per condition and a small video (for CI).
    progress : bool
        Progress bars.
    workers : int
        Processes running Table I's episodes (the figures do not depend on it).
    env_id : str
        Registered env id.
    playback : Playback
        The MPC of the sped-up conditions and of the video: its speed is the fast speed of the
        table (the other is 1x), its preview and options go to the ``mpc`` conditions.

    Returns
    -------
    dict
        ``table`` (Markdown), ``table1_json``, ``figure4``, ``figure5``, ``video`` (paths),
        ``video_success``, ``conditions`` and ``reductions`` (as in Table I's JSON),
        ``wall_time_s``.
    """
    from dpl_aug_env.table1 import (
        Condition,
        format_table1,
        run_table1,
        save_traces,
        write_figures,
    )
    from dpl_aug_env.video import record_rollout

    start = time.perf_counter()
    checkpoint = NamedPolicy("sarnn", resolve_checkpoint(checkpoint)).validate(env_id).checkpoint
    check_workers(workers)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    max_steps = FAST_STEPS if fast else None
    episodes = 1 if fast else episodes
    speeds = (1.0, playback.speed)
    conditions = [
        Condition(name, speed, options=dict(playback.options) if name == "mpc" else {})
        for speed in speeds
        for name in ("linear", "mpc")
    ]
    result, traces = run_table1(
        "sarnn",
        episodes=episodes,
        first_seed=first_seed,
        conditions=conditions,
        preview=playback.preview,
        checkpoint=checkpoint,
        progress=progress,
        max_steps=max_steps,
        workers=workers,
        env_id=env_id,
    )
    table_path = write_json(out / "table1.json", result, env_id=env_id, checkpoint=checkpoint)
    save_traces(out / "table1.traces.npz", traces)
    figures = write_figures(traces, speeds, out, policy="sarnn", seed=first_seed)
    video = record_rollout(
        out / f"sarnn_{playback.speed:g}x_{playback.smoother}.mp4",
        "sarnn",
        seed=first_seed,
        playback=playback,
        checkpoint=checkpoint,
        fast=fast,
        max_steps=max_steps,
        env_id=env_id,
    )
    return {
        "table": format_table1(result),
        "table1_json": str(table_path),
        "figure4": str(figures["figure4"]),
        "figure5": str(figures["figure5"]),
        "video": video["video"],
        "video_success": video["success"],
        "conditions": [
            {k: v for k, v in row.items() if k != "per_episode"} for row in result["conditions"]
        ],
        "reductions": result["reductions"],
        "wall_time_s": time.perf_counter() - start,
    }
