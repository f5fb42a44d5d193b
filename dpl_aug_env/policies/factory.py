"""Named policies: the scripted demonstrator, SARNN and the open-loop replay, built by name.

:func:`make_policy` builds one policy for one episode; :class:`NamedPolicy` is its picklable
recipe (what worker processes receive). The episodes themselves run in
:func:`dpl_aug_env.rollout.run_episode`.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, replace
from typing import Any

import gymnasium as gym
import numpy as np

from dpl_aug_env._registration import V0_ENV_ID, V1_ENV_ID
from dpl_aug_env.policies.replay import ReplayPolicy
from dpl_aug_env.rollout import EpisodeObserver, Transition, run_episode

POLICIES = ("expert", "expert-clean", "sarnn", "replay")
"""Policies :func:`make_policy` builds by name: the scripted demonstrator in its two styles
(``human``: a varied pace; ``clean``: constant), SARNN (the packaged checkpoint, or
``checkpoint=``), and ``replay``: the demonstrator's actions on one source seed
(:data:`REPLAY_SEED`), replayed open loop on every seed (:class:`ReplayPolicy`), the baseline
that a task which needs perception must defeat."""
DEMONSTRATOR_POLICIES = ("expert", "expert-clean")
"""The named policies that are the scripted demonstrator."""
REPLAY_SEED = 1000
"""Default source seed of the ``replay`` policy (the first demonstration seed)."""
PIXEL_POLICIES = frozenset({"sarnn"})
"""Named policies that see the head camera (their env needs ``obs_mode="pixels"``)."""


def make_policy(
    name: str,
    env: gym.Env,
    seed: int | None = None,
    checkpoint: str | os.PathLike | None = None,
    replay_seed: int = REPLAY_SEED,
) -> Any:
    """Return the named policy for one episode in ``env``.

    Parameters
    ----------
    name : str
        One of :data:`POLICIES`.
    env : gymnasium.Env or None
        The env the policy acts in (the scripted demonstrator reads its privileged state; the
        ``replay`` policy records its source episode in it, before the episode's own reset).
        None is accepted for ``"sarnn"`` only: no env id is checked and the default env's
        packaged checkpoint is the default.
    seed : int, optional
        Seed of the demonstrator's randomness (its pace and pauses).
    checkpoint : path, optional
        SARNN weights for ``name="sarnn"`` (default: the packaged checkpoint of ``env``'s id,
        :func:`default_checkpoint_for`); a checkpoint trained on another env id than ``env``'s
        warns (``UserWarning``).
    replay_seed : int
        Source seed of the ``replay`` policy.

    Raises
    ------
    ValueError
        Unknown name (the message lists :data:`POLICIES`), or a checkpoint given to a policy
        that has none.
    """
    if name not in POLICIES:
        raise ValueError(f"unknown policy {name!r}; known policies: {', '.join(POLICIES)}")
    if name == "sarnn":
        from dpl_aug_env.policies import SARNNPolicy

        env_id = env_id_of(env) if env is not None else None
        if checkpoint is None:
            checkpoint = default_checkpoint_for(env_id)
        policy = SARNNPolicy(checkpoint)
        policy.checkpoint.check_env_id(env_id)
        return policy
    if checkpoint is not None:
        raise ValueError(f"policy {name!r} takes no checkpoint (only 'sarnn' does)")
    if name == "replay":
        return ReplayPolicy(recorded_actions(env, replay_seed))
    style = "human" if name == "expert" else "clean"
    return make_demonstrator(env, style, seed)


def env_id_of(env: gym.Env) -> str | None:
    """Return the registered id of ``env`` (through its wrappers), or None for a bare instance.

    A bare :class:`~dpl_aug_env.envs.GarmentPickPlaceV1Env` or
    :class:`~dpl_aug_env.envs.GarmentPickPlaceEnv` counts as its own version's id.
    """
    spec = getattr(env, "spec", None)
    if spec is not None:
        return spec.id
    from dpl_aug_env.envs.garment_pick_place import GarmentPickPlaceEnv
    from dpl_aug_env.envs.garment_pick_place_v1 import GarmentPickPlaceV1Env

    base = env.unwrapped
    if isinstance(base, GarmentPickPlaceV1Env):
        return V1_ENV_ID
    if type(base) is GarmentPickPlaceEnv:
        return V0_ENV_ID
    return None


def default_checkpoint_for(env_id: str | None) -> str:
    """Return the packaged SARNN checkpoint trained on ``env_id`` (the default env's for None).

    Raises
    ------
    ValueError
        For an env id no packaged checkpoint was trained on, listing those that have one.
    """
    from dpl_aug_env.policies.checkpoint import default_checkpoint_path

    return os.fspath(default_checkpoint_path(env_id))


def make_demonstrator(
    env: gym.Env,
    style: str = "human",
    seed: int | None = None,
) -> Any:
    """Return the scripted demonstrator of the env's task version.

    v1 (:class:`~dpl_aug_env.envs.GarmentPickPlaceV1Env`) gets the collision-free, closed-loop
    :class:`~dpl_aug_env.envs.expert_v1.ScriptedDemonstratorV1`; v0 and the other garment envs
    keep :class:`~dpl_aug_env.envs.expert.ScriptedDemonstrator`, so their figures stay
    reproducible.
    """
    from dpl_aug_env.envs.garment_pick_place_v1 import GarmentPickPlaceV1Env

    if isinstance(env.unwrapped, GarmentPickPlaceV1Env):
        from dpl_aug_env.envs.expert_v1 import ScriptedDemonstratorV1

        return ScriptedDemonstratorV1(env, style=style, seed=seed)
    from dpl_aug_env.envs.expert import ScriptedDemonstrator

    return ScriptedDemonstrator(env, style=style, seed=seed)


_RECORDINGS: dict[tuple[str, int], np.ndarray] = {}


def recorded_actions(env: gym.Env, seed: int = REPLAY_SEED) -> np.ndarray:
    """Return the scripted demonstrator's actions in an episode of ``seed`` in ``env``.

    Recorded once per process and env recipe (cached), by :func:`run_episode` in ``env`` itself:
    call it before the episode the replay is for resets ``env``.

    Returns
    -------
    numpy.ndarray
        (T, 9) float32, T the episode's steps.
    """
    spec = env.spec
    key = (repr((spec.id, sorted((k, repr(v)) for k, v in spec.kwargs.items()))) if spec else
           repr(type(env.unwrapped)), int(seed))  # fmt: skip
    if key not in _RECORDINGS:
        rows: list[np.ndarray] = []

        class Keep(EpisodeObserver):
            def on_step(self, env: gym.Env, transition: Transition) -> None:
                rows.append(transition.action)

        run_episode(env, make_demonstrator(env, "human", seed), seed,
                    observers=[Keep()])  # fmt: skip
        _RECORDINGS[key] = np.stack(rows)
    return _RECORDINGS[key].copy()


@dataclass(frozen=True)
class NamedPolicy:
    """A picklable recipe for a named policy: ``NamedPolicy("sarnn", checkpoint)(env, seed)``.

    Attributes
    ----------
    name : str
        One of :data:`POLICIES`.
    checkpoint : str, optional
        SARNN weights (default: the packaged checkpoint).
    replay_seed : int
        Source seed of the ``replay`` policy.
    """

    name: str
    checkpoint: str | None = None
    replay_seed: int = REPLAY_SEED

    def __post_init__(self) -> None:
        if self.name not in POLICIES:
            raise ValueError(f"unknown policy {self.name!r}; known policies: {', '.join(POLICIES)}")
        if self.checkpoint is not None and self.name != "sarnn":
            raise ValueError(f"policy {self.name!r} takes no checkpoint (only 'sarnn' does)")

    @property
    def fingerprint(self) -> dict[str, Any]:
        """What identifies the recipe in a dataset's fingerprint (a collection resumes on it)."""
        return {
            "name": self.name,
            "checkpoint": self.checkpoint,
            "replay_seed": self.replay_seed,
            # Recipes made while the demonstrator had a hold check recorded it as None; kept, so
            # that their datasets still resume.
            "min_hold_height": None,
        }

    def validate(self, env_id: str | None = None) -> NamedPolicy:
        """Load the checkpoint once, so that a bad file fails before any episode.

        Parameters
        ----------
        env_id : str, optional
            The env the policy will act in: without a checkpoint, ``"sarnn"`` is given the
            packaged one of this env (:func:`default_checkpoint_for`).

        Returns
        -------
        NamedPolicy
            ``self``, or a copy naming the packaged checkpoint it resolved to.

        Raises
        ------
        FileNotFoundError, dpl_aug_env.policies.checkpoint.CheckpointError
            For a missing or unreadable checkpoint.
        ValueError
            No packaged checkpoint for ``env_id``.
        """
        if self.name != "sarnn":
            return self
        from dpl_aug_env.policies import load_checkpoint

        resolved = self
        if self.checkpoint is None:
            resolved = replace(self, checkpoint=default_checkpoint_for(env_id))
        load_checkpoint(resolved.checkpoint)
        return resolved

    @property
    def sees_pixels(self) -> bool:
        """Whether the policy reads the head camera."""
        return self.name in PIXEL_POLICIES

    def __call__(self, env: gym.Env, seed: int) -> Any:
        """Build the policy for the episode of ``seed`` in ``env``."""
        return make_policy(
            self.name,
            env,
            seed=seed,
            checkpoint=self.checkpoint,
            replay_seed=self.replay_seed,
        )


__all__ = [
    "DEMONSTRATOR_POLICIES",
    "PIXEL_POLICIES",
    "POLICIES",
    "REPLAY_SEED",
    "NamedPolicy",
    "default_checkpoint_for",
    "env_id_of",
    "make_demonstrator",
    "make_policy",
    "recorded_actions",
]
