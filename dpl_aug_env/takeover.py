"""Episodes a learned policy starts and the scripted demonstrator finishes: recovery data.

A policy cloned from demonstrations learns from the demonstrator's states only; once its own
small errors take it off them it meets states it has never seen an answer for, and the errors
compound (the problem DAgger addresses: Ross, Gordon and Bagnell, AISTATS 2011). In a takeover
episode the learned policy plays the first ``k`` policy steps and the scripted demonstrator
then goes on from wherever the arm and the garment are
(:meth:`~dpl_aug_env.envs.expert_v1.ScriptedDemonstratorV1.take_over`): a successful one shows
the way back from a state the learned policy itself reached. It is intervention data in the
manner of HG-DAgger (Kelly et al., ICRA 2019), with the hand-over step drawn at random instead
of chosen by a person watching.

:class:`Takeover` is a picklable policy factory, so :func:`dpl_aug_env.data.collect` records
takeover episodes like any other policy's (kept by success, resumable, in parallel); each
episode's metadata holds ``policy_record``: the hand-over step and what the demonstrator's
plan started with. ``dpl-aug takeover`` is the command.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dpl_aug_env.policies.factory import make_demonstrator, make_policy
from dpl_aug_env.rollout import reset_policy


class TakeoverPolicy:
    """Play ``learner`` for ``switch_step`` policy steps, then ``demonstrator`` to the end.

    Parameters
    ----------
    learner
        Any policy with ``act(obs)`` (a :class:`~dpl_aug_env.policies.SARNNPolicy`).
    demonstrator : ScriptedDemonstratorV1
        The v1 demonstrator of the same env; it must have ``take_over``.
    switch_step : int
        Policy steps the learner plays (>= 0; 0: the demonstrator plays the whole episode from
        its own reset plan, re-planned from the reset state).
    """

    def __init__(self, learner: Any, demonstrator: Any, switch_step: int) -> None:
        if (
            isinstance(switch_step, bool)
            or not isinstance(switch_step, int | np.integer)
            or switch_step < 0
        ):
            raise ValueError(f"switch_step must be an int >= 0, got {switch_step!r}")
        if not callable(getattr(demonstrator, "take_over", None)):
            raise ValueError(
                f"{type(demonstrator).__name__} cannot take over an episode (no take_over); "
                "takeover episodes need GarmentPickPlace-v1's ScriptedDemonstratorV1"
            )
        self.learner = learner
        self.demonstrator = demonstrator
        self.switch_step = int(switch_step)
        self.step = 0
        self.took_over: str | None = None

    def reset(self, seed: int | None = None) -> None:
        """Reset both policies for a new episode (after ``env.reset``)."""
        reset_policy(self.learner, seed)
        self.demonstrator.reset(seed=seed)
        self.step = 0
        self.took_over = None

    def act(self, observation: Any) -> np.ndarray:
        """Return the next joint targets (9,) float32: the learner's, then the demonstrator's."""
        if self.step < self.switch_step:
            self.step += 1
            return np.asarray(self.learner.act(observation), dtype=np.float32)
        if self.took_over is None:
            self.took_over = self.demonstrator.take_over(self.step)
        self.step += 1
        return np.asarray(self.demonstrator.act(observation), dtype=np.float32)

    def episode_metadata(self) -> dict[str, Any]:
        """Return the episode's hand-over: ``switch_step``, ``took_over`` and the grasps tried.

        ``took_over`` is ``"carry"`` (the garment was held) or ``"grasp"``, or None when the
        episode ended before the hand-over step.
        """
        return {
            "switch_step": self.switch_step,
            "took_over": self.took_over,
            "demonstrator_attempts": int(getattr(self.demonstrator, "attempts", 0)),
        }


@dataclass(frozen=True)
class Takeover:
    """A picklable factory of :class:`TakeoverPolicy`: ``Takeover(ckpt, 20, 150)(env, seed)``.

    The episode of ``seed`` hands over at a step drawn uniformly from
    ``[first_step, last_step]`` by ``numpy.random.default_rng(seed)``, so a collection's
    episodes are reproducible and independent of the worker count.

    Attributes
    ----------
    checkpoint : str
        The learner's SARNN weights (a file; the packaged ones are
        :func:`dpl_aug_env.policies.factory.default_checkpoint_for`'s).
    first_step, last_step : int
        Range of the hand-over step [policy steps, 10 Hz], both included, ``0 <= first <=
        last``.
    style : str
        The demonstrator's style, ``"human"`` (as in the demonstrations) or ``"clean"``.
    """

    checkpoint: str
    first_step: int = 20
    last_step: int = 150
    style: str = "human"

    def __post_init__(self) -> None:
        for name in ("first_step", "last_step"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ValueError(f"{name} must be an int >= 0, got {value!r}")
        if self.first_step > self.last_step:
            raise ValueError(
                f"first_step ({self.first_step}) must not exceed last_step ({self.last_step})"
            )
        from dpl_aug_env.envs.expert import STYLES

        if self.style not in STYLES:
            raise ValueError(f"style must be one of {STYLES}, got {self.style!r}")
        if not Path(self.checkpoint).is_file():
            raise ValueError(f"checkpoint {self.checkpoint!r} is not a file")

    def switch_step(self, seed: int) -> int:
        """Return the hand-over step [policy steps] of the episode of ``seed``."""
        rng = np.random.default_rng(seed)
        return int(rng.integers(self.first_step, self.last_step + 1))

    @property
    def fingerprint(self) -> dict[str, Any]:
        """What identifies the factory in a dataset (the checkpoint by its SHA-256)."""
        digest = hashlib.sha256(Path(self.checkpoint).read_bytes()).hexdigest()
        return {
            "takeover": {
                "checkpoint": {"name": os.path.basename(self.checkpoint), "sha256": digest},
                "first_step": self.first_step,
                "last_step": self.last_step,
                "style": self.style,
            }
        }

    def __call__(self, env: Any, seed: int) -> TakeoverPolicy:
        """Build the takeover policy of the episode of ``seed`` in ``env``."""
        learner = make_policy("sarnn", env, seed=seed, checkpoint=self.checkpoint)
        demonstrator = make_demonstrator(env, self.style, seed)
        return TakeoverPolicy(learner, demonstrator, self.switch_step(seed))


__all__ = ["Takeover", "TakeoverPolicy"]
