"""Paired arms of the v1 demonstrator: each arm one change, every arm on the same seeds.

Shared by the grasp studies (``studies/grasp_*``, ``studies/hold_check``), which put this folder
on ``sys.path``; it is not part of the package.

A study of the grasp compares arms (the demonstrator with other :class:`ExpertV1Params`, or in
an env whose physics is changed) episode by episode on one range of seeds, so that the exact
McNemar test (:func:`~dpl_aug_env.stats.paired_success_test`) pairs them. This module holds the
parts such a study shares:

- :func:`add_seed_arguments` and :func:`seeds_of`: ``--seeds N --first-seed S --workers W``;
- :class:`DemonstratorTask`: one episode per seed of the ``human`` demonstrator, seeded like
  ``dpl-aug evaluate --policy expert`` (picklable, for :func:`~dpl_aug_env.rollout.run_episodes`);
- :class:`HoldRecorder`: the demonstrator that records, after every lift inside the drum, how
  high the cloth sits on the pads (and re-plans nothing on it);
- :func:`play_arms`, :func:`summarise_holds` and :func:`report_arms`: run the arms an earlier
  JSON lacks, summarise each against a baseline arm, and write the JSON.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import gymnasium as gym
import numpy as np

from dpl_aug_env._jsonio import write_json
from dpl_aug_env._registration import V1_ENV_ID
from dpl_aug_env.envs.expert_v1 import DemonstratorPace, ExpertV1Params, ScriptedDemonstratorV1
from dpl_aug_env.rollout import run_episode, run_episodes
from dpl_aug_env.stats import format_count, paired_success_test

TIP_HOLD_MM = 0.5
"""A first hold lower than this above either pad's tip counts as a hold at the tips [mm]."""


def add_seed_arguments(parser: argparse.ArgumentParser, first_seed: int, what: str) -> None:
    """Add ``--seeds N`` (``what`` says what they count), ``--first-seed`` and ``--workers``."""
    parser.add_argument("--seeds", type=int, default=20, help=what)
    parser.add_argument("--first-seed", type=int, default=first_seed)
    parser.add_argument("--workers", type=int, default=1)


def seeds_of(parser: argparse.ArgumentParser, args: argparse.Namespace) -> range:
    """Return the seeds of ``args`` (from :func:`add_seed_arguments`); refuse counts below 1."""
    if args.seeds < 1 or args.workers < 1:
        parser.error("--seeds and --workers must be >= 1")
    return range(args.first_seed, args.first_seed + args.seeds)


class HoldRecorder(ScriptedDemonstratorV1):
    """The v1 demonstrator that records the hold after each lift inside the drum.

    :attr:`holds` gets, per lift, the lower of the two pads' mean contact heights above their
    tips [mm] (``GarmentPickPlaceEnv.garment_hold_heights``), or None when a pad does not touch
    the garment. The lift always holds: the plan is the plain demonstrator's. Takes the
    arguments of :class:`ScriptedDemonstratorV1`.
    """

    def __init__(self, env, **kwargs) -> None:
        params = kwargs.pop("params", None) or ExpertV1Params()
        super().__init__(env, params=replace(params, lift_check=True), **kwargs)
        self.holds: list[float | None] = []

    def lift_holds(self) -> bool:
        """Record the hold [mm]; return True (nothing is re-planned on it)."""
        left, right = self.env.garment_hold_heights()
        if len(left) and len(right):
            self.holds.append(round(1000 * min(float(left.mean()), float(right.mean())), 2))
        else:
            self.holds.append(None)
        return True


@dataclass(frozen=True)
class DemonstratorTask:
    """One episode per seed of the v1 demonstrator (``human`` style, seeded with the episode).

    Attributes
    ----------
    params : ExpertV1Params
        The grasp's geometry.
    pace : DemonstratorPace, optional
        Hand and joint speeds (default: the demonstrator's).
    record_holds : bool
        Play a :class:`HoldRecorder` and record its holds (``holds_mm``) and its largest
        inverse-kinematics error (``ik_error_max_m``) per episode.

    Notes
    -----
    A subclass changes the env (:meth:`make_env`, :meth:`env_key`), the demonstrator
    (:meth:`demonstrator`) or what else is recorded (:meth:`details`).
    """

    params: ExpertV1Params = field(default_factory=ExpertV1Params)
    pace: DemonstratorPace | None = None
    record_holds: bool = False

    def make_env(self) -> gym.Env:
        """Build the v1 env without the camera (the demonstrator does not look)."""
        return gym.make(V1_ENV_ID, obs_mode="state")

    def env_key(self) -> str:
        """Identify the env (workers build one env per key)."""
        return f"{V1_ENV_ID} state"

    def demonstrator(self, env: gym.Env, seed: int) -> ScriptedDemonstratorV1:
        """Build the episode's demonstrator."""
        kind = HoldRecorder if self.record_holds else ScriptedDemonstratorV1
        return kind(env, style="human", seed=seed, pace=self.pace, params=self.params)

    def details(self, demonstrator: ScriptedDemonstratorV1) -> dict:
        """Return what else to record of an episode, from its demonstrator."""
        if not isinstance(demonstrator, HoldRecorder):
            return {}
        errors = demonstrator.ik_errors
        return {
            "holds_mm": demonstrator.holds,
            "ik_error_max_m": round(max(errors), 4) if errors else None,
        }

    def run(self, env: gym.Env, seed: int) -> dict:
        """Run the episode of ``seed``: success, stage, task time [s], grasps, failed checks."""
        from dpl_aug_env.evaluation import StageObserver

        demonstrator = self.demonstrator(env, seed)
        stage = StageObserver(env.unwrapped.config.success_fraction)
        outcome = run_episode(env, demonstrator, seed, observers=[stage])
        return {
            "seed": seed,
            "success": outcome.success,
            "stage": stage.stage(outcome.success),
            "task_time_s": round(outcome.task_time_s, 2) if outcome.success else None,
            "attempts": demonstrator.attempts,
            "events": [name for _, name in demonstrator.events],
            **self.details(demonstrator),
        }


def summarise_holds(episodes: Sequence[dict], baseline: Sequence[dict] | None) -> dict:
    """Success, first holds at the tips, median first hold; McNemar against ``baseline``.

    ``episodes`` are :class:`DemonstratorTask` results with ``record_holds``; the first hold of
    an episode is its first lift's.
    """
    first = [e["holds_mm"][0] for e in episodes if e["holds_mm"] and e["holds_mm"][0] is not None]
    summary = {
        "episodes": len(episodes),
        "success": format_count([e["success"] for e in episodes]),
        "first_holds_below_tip_mm": format_count([h < TIP_HOLD_MM for h in first]),
        "median_first_hold_mm": round(float(np.median(first)), 2) if first else None,
        "failures": [
            (e["seed"], e["stage"], e["holds_mm"][:1]) for e in episodes if not e["success"]
        ],
    }
    if baseline is not None:
        summary["against_plain"] = paired_success_test(
            [e["success"] for e in baseline], [e["success"] for e in episodes]
        )
    return summary


def play_arms(
    parser: argparse.ArgumentParser,
    args: argparse.Namespace,
    names_option: str,
    known: Mapping[str, Any],
    task_of: Callable[[str], Any],
) -> dict[str, list[dict]]:
    """Run the arms named by ``names_option`` (``--variants``, ``--arms``) that ``--reuse`` lacks.

    ``known`` holds the valid names; ``task_of(name)`` builds an arm's picklable episode task.
    Returns every arm's episodes by name (those reused first), in the order of ``args.seeds``.
    """
    seeds = seeds_of(parser, args)
    flag = "--" + names_option
    names = [name for name in getattr(args, names_option).split(",") if name]
    unknown = [name for name in names if name not in known]
    if unknown or not names:
        parser.error(f"{flag}: unknown {unknown}; use some of {', '.join(known)}")
    arms: dict[str, list[dict]] = {}
    if args.reuse:
        try:
            with open(args.reuse) as file:
                arms = json.load(file)["per_episode"]
        except (OSError, ValueError, KeyError, TypeError) as error:
            parser.error(f"--reuse {args.reuse}: not a JSON of this script ({error!r})")
        for name, episodes in arms.items():
            if name not in known or [e["seed"] for e in episodes] != list(seeds):
                parser.error(f"--reuse {args.reuse}: {name!r} is not one of {flag} on {seeds}")
    for name in names:
        if name not in arms:
            arms[name] = run_episodes(task_of(name), seeds, workers=args.workers)
            print(f"{name}: {format_count([e['success'] for e in arms[name]])}", flush=True)
    return arms


def report_arms(
    args: argparse.Namespace, start: float, summary: dict, arms: dict[str, list[dict]]
) -> None:
    """Print ``summary``; with ``--json``, write it, every arm's episodes and the wall time [s]."""
    print(json.dumps(summary, indent=2))
    if args.json:
        write_json(
            args.json,
            {
                "env_id": V1_ENV_ID,
                "policy": "expert",
                "first_seed": args.first_seed,
                "reused_from": args.reuse,
                "wall_s": round(time.perf_counter() - start, 1),
                "summary": summary,
                "per_episode": arms,
            },
        )


__all__ = [
    "TIP_HOLD_MM",
    "DemonstratorTask",
    "HoldRecorder",
    "add_seed_arguments",
    "play_arms",
    "report_arms",
    "seeds_of",
    "summarise_holds",
]
