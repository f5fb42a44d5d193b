"""What defines a collection: :class:`CollectionConfig`, its env (:func:`make_env`) and policy.

A dataset's settings are its fingerprint (:meth:`CollectionConfig.fingerprint`): a rerun with
equal settings resumes the dataset, other settings are refused. The policy of a collection is a
name of :data:`dpl_aug_env.policies.factory.POLICIES`, a SARNN checkpoint path, or a picklable
factory ``factory(env, seed) -> policy`` (:data:`PolicySpec`).
"""

from __future__ import annotations

import inspect
import json
import numbers
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym

from dpl_aug_env._registration import DEFAULT_ENV_ID
from dpl_aug_env.data.resample import (
    frames_per_dataset_period,
    observations_per_dataset_period,
)
from dpl_aug_env.policies.factory import POLICIES, make_policy
from dpl_aug_env.validation import check_positive_int, check_speed

KEEP_MODES = ("success", "all")
DEFAULT_ENV_KWARGS: dict[str, Any] = {"obs_mode": "pixels"}
ENV_SMOOTHER = "env-linear"
"""Name recorded as the smoother of episodes driven by the env's own linear interpolation."""

PolicySpec = str | os.PathLike | Callable[[gym.Env, int], Any]
"""A policy name of :data:`dpl_aug_env.policies.factory.POLICIES`, a SARNN checkpoint path, or a
factory ``factory(env, seed) -> policy`` (picklable for ``workers > 1``)."""


def _is_real(value: Any) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def _json_ready(value: Any, what: str) -> Any:
    try:
        return json.loads(json.dumps(value))
    except (TypeError, ValueError) as error:
        raise ValueError(
            f"{what} must be JSON-ready (str, numbers, lists, dicts): {error}"
        ) from None


def _checkpoint_identity(path: Path) -> dict[str, str]:
    from dpl_aug_env.policies.identity import PACKAGED_CHECKPOINT_PREFIX, checkpoint_identity

    identity = checkpoint_identity(path)  # a packaged file already has its portable name
    name = identity["checkpoint"]
    if not name.startswith(PACKAGED_CHECKPOINT_PREFIX):
        name = path.name
    return {"checkpoint": name, "sha256": identity["checkpoint_sha256"]}


def portable_fingerprint(fingerprint: Mapping[str, Any]) -> dict[str, Any]:
    """Return ``fingerprint`` with its policy's checkpoint named by the file name alone.

    Datasets written before checkpoints were named without their directory recorded the
    absolute path; this view of both fingerprints lets such a dataset resume (the SHA-256 still
    has to match).
    """
    out = dict(fingerprint)
    policy = out.get("policy")
    if isinstance(policy, Mapping) and isinstance(policy.get("checkpoint"), str):
        out["policy"] = {**policy, "checkpoint": Path(policy["checkpoint"]).name}
    return out


def policy_identity(policy: PolicySpec, env_id: str | None = None) -> Any:
    """Return what identifies a policy in a dataset's fingerprint.

    A name is itself (``"sarnn"`` with the packaged checkpoint of ``env_id``, default the
    default env's); a checkpoint file is its name and SHA-256, with no directory, so that a
    dataset resumes from another clone, install or working directory (a packaged checkpoint is
    named ``dpl_aug_env/policies/checkpoints/NAME``, as results name it); a factory is its
    ``fingerprint`` attribute if it has one, else its qualified name (so a rerun resumes).
    """
    if isinstance(policy, str | os.PathLike):
        text = os.fspath(policy)
        if text in POLICIES:
            if text == "sarnn":  # the packaged checkpoint: identified by its contents
                from dpl_aug_env.policies.checkpoint import default_checkpoint_path

                packaged = default_checkpoint_path(env_id)
                if packaged.is_file():
                    return {"name": text, **_checkpoint_identity(packaged)}
            return text
        path = Path(text).expanduser()
        if not path.is_file():
            raise ValueError(
                f"unknown policy {text!r}: use one of {', '.join(POLICIES)} or the path of a "
                "SARNN checkpoint file"
            )
        return _checkpoint_identity(path)
    if callable(policy):
        custom = getattr(policy, "fingerprint", None)
        if custom is not None:
            return _json_ready(custom, "a policy factory's fingerprint")
        target = policy if inspect.isfunction(policy) or inspect.isclass(policy) else type(policy)
        return f"{target.__module__}:{target.__qualname__}"
    raise ValueError(
        f"policy must be a name, a checkpoint path or a factory(env, seed), got {policy!r}"
    )


@dataclass(frozen=True)
class CollectionConfig:
    """The settings that define a dataset: a rerun with equal settings resumes it.

    Attributes
    ----------
    policy : str, path or callable
        See :data:`PolicySpec`.
    env_id : str
        Gymnasium id of the env.
    env_kwargs : dict
        ``gym.make`` keyword arguments (JSON-ready), over :data:`DEFAULT_ENV_KWARGS`.
    speed : float
        Speed multiplier s; ``1`` with ``smoother=None`` uses the env's own interpolation.
    smoother : str, optional
        Smoother name for :class:`~dpl_aug_env.wrappers.SpeedSmoothingWrapper` (``"mpc"``,
        ``"linear"``, ...); required when ``speed != 1``.
    smoother_options : dict
        Passed to the wrapper (e.g. ``{"solver": "daqp"}``); JSON-ready.
    preview : int
        Waypoints per action; ``> 1`` needs a policy with ``reference(obs, horizon)`` (the next
        waypoints, without advancing) and ``act(obs)`` (which advances and gives the first).
    dataset_period : float
        Period of the dataset [s].
    keep : {"success", "all"}
        Which episodes go into the dataset.
    first_seed : int
        Seed of attempt 0.
    max_steps : int, optional
        Cap on policy steps per episode (below the env's time limit); default: the limit.
    governor : dict, optional
        A speed per step (:class:`~dpl_aug_env.wrappers.SpeedGovernor` settings, JSON-ready);
        needs a smoother. It sets the speed of every step, so ``speed`` then only labels the
        reset frame and the metadata (each episode's ``mean_speed`` is the pace it ran at); the
        frames are the wrapper's captures on the dataset grid.
    """

    policy: Any
    env_id: str = DEFAULT_ENV_ID
    env_kwargs: Mapping[str, Any] = field(default_factory=dict)
    speed: float = 1.0
    smoother: str | None = None
    smoother_options: Mapping[str, Any] = field(default_factory=dict)
    preview: int = 1
    dataset_period: float = 0.1
    keep: str = "success"
    first_seed: int = 0
    max_steps: int | None = None
    governor: Mapping[str, Any] | None = None
    policy_id: Any = field(init=False, compare=False, repr=False)

    def __post_init__(self) -> None:
        if not isinstance(self.env_id, str):
            raise ValueError(f"env_id must be a str, got {self.env_id!r}")
        object.__setattr__(self, "policy_id", policy_identity(self.policy, self.env_id))
        kwargs = {**DEFAULT_ENV_KWARGS, **_json_ready(dict(self.env_kwargs), "env_kwargs")}
        object.__setattr__(self, "env_kwargs", kwargs)
        options = _json_ready(dict(self.smoother_options), "smoother_options")
        object.__setattr__(self, "smoother_options", options)
        object.__setattr__(self, "speed", check_speed(self.speed))
        if self.smoother is None:
            if self.speed != 1.0:
                raise ValueError(
                    f"speed {self.speed} needs a smoother (e.g. 'mpc', or 'linear' for the "
                    "paper's baseline): the env alone plays waypoints at speed 1"
                )
            if options or self.preview != 1 or self.governor is not None:
                raise ValueError("smoother_options, preview and governor need a smoother")
        elif not isinstance(self.smoother, str):
            raise ValueError(f"smoother must be a name (str), got {self.smoother!r}")
        check_positive_int(self.preview, "preview")
        if self.governor is not None:
            from dpl_aug_env.wrappers.governor import SpeedGovernor

            governor = SpeedGovernor.coerce(self.governor).to_dict()
            object.__setattr__(self, "governor", governor)
        if not (_is_real(self.dataset_period) and self.dataset_period > 0):
            raise ValueError(f"dataset_period must be a positive number, got {self.dataset_period}")
        object.__setattr__(self, "dataset_period", float(self.dataset_period))
        if self.keep not in KEEP_MODES:
            raise ValueError(f"keep must be one of {KEEP_MODES}, got {self.keep!r}")
        if isinstance(self.first_seed, bool) or not isinstance(self.first_seed, int):
            raise ValueError(f"first_seed must be an int, got {self.first_seed!r}")
        if self.max_steps is not None and (
            isinstance(self.max_steps, bool)
            or not isinstance(self.max_steps, int)
            or self.max_steps < 1
        ):
            raise ValueError(f"max_steps must be an int >= 1 or None, got {self.max_steps!r}")

    @property
    def wrapped(self) -> bool:
        """Whether episodes run through :class:`~dpl_aug_env.wrappers.SpeedSmoothingWrapper`."""
        return self.smoother is not None

    def fingerprint(self) -> dict[str, Any]:
        """JSON-ready settings compared on resume (the episode count is not among them)."""
        return {
            "policy": self.policy_id,
            "env_id": self.env_id,
            "env_kwargs": dict(self.env_kwargs),
            "speed": self.speed,
            "smoother": self.smoother or ENV_SMOOTHER,
            "smoother_options": dict(self.smoother_options),
            "preview": self.preview,
            "dataset_period": self.dataset_period,
            "keep": self.keep,
            "first_seed": self.first_seed,
            "max_steps": self.max_steps,
            **({} if self.governor is None else {"governor": dict(self.governor)}),
        }

    def env_key(self) -> str:
        """Key of the env this configuration runs in (for the per-process env cache)."""
        return json.dumps(
            [
                self.env_id,
                self.env_kwargs,
                self.speed,
                self.smoother,
                self.smoother_options,
                self.preview,
                self.governor,
            ],
            sort_keys=True,
        )


def make_env(config: CollectionConfig) -> gym.Env:
    """Build the env of a collection: ``gym.make`` plus, if a smoother is set, the wrapper.

    The wrapper captures observations on the dataset's grid (``capture_period``) when the
    speed puts the grid instants inside its steps
    (:func:`~dpl_aug_env.data.resample.observations_per_dataset_period` is None) or when a
    governor varies it.

    Raises
    ------
    ValueError
        The dataset period is not a whole number of control ticks, or, without a smoother, not
        a whole number of the env's own steps.
    """
    env = gym.make(config.env_id, **config.env_kwargs)
    try:
        periods = env.unwrapped.config
        per_period = observations_per_dataset_period(
            config.dataset_period, periods.policy_period, config.speed, periods.control_period
        )
        if per_period is None and not config.wrapped:
            frames_per_dataset_period(
                config.dataset_period,
                periods.policy_period,
                config.speed,
                periods.control_period,
            )
    except Exception:
        env.close()
        raise
    if config.wrapped:
        from dpl_aug_env.wrappers import SpeedSmoothingWrapper

        try:
            env = SpeedSmoothingWrapper(
                env,
                speed=config.speed,
                smoother=config.smoother,
                preview=config.preview,
                capture_period=(
                    config.dataset_period
                    if per_period is None or config.governor is not None
                    else None
                ),
                governor=config.governor,
                **config.smoother_options,
            )
        except Exception:
            env.close()
            raise
    return env


def build_policy(spec: PolicySpec, env: gym.Env, seed: int) -> Any:
    """Instantiate the policy of one episode.

    Raises
    ------
    ValueError
        Unknown name, missing file, or an object with neither ``act`` nor ``predict``.
    """
    if isinstance(spec, str | os.PathLike):
        text = os.fspath(spec)
        if text in POLICIES:
            return make_policy(text, env, seed=seed)
        policy = _load_checkpoint(Path(text), env)
    elif callable(spec):
        policy = spec(env, seed)
    else:
        raise ValueError(f"cannot build a policy from {spec!r}")
    if not (hasattr(policy, "act") or hasattr(policy, "predict")):
        raise ValueError(
            f"a policy needs act(obs) or predict(obs); {type(policy).__name__} has neither"
        )
    return policy


def _load_checkpoint(path: Path, env: gym.Env) -> Any:
    try:
        from dpl_aug_env.policies import SARNNPolicy
    except ImportError as error:
        raise ValueError(
            f"cannot load the checkpoint {path}: dpl_aug_env.policies.SARNNPolicy is not "
            f"available ({error})"
        ) from error
    return SARNNPolicy.load(path)


__all__ = [
    "DEFAULT_ENV_KWARGS",
    "ENV_SMOOTHER",
    "KEEP_MODES",
    "CollectionConfig",
    "PolicySpec",
    "build_policy",
    "make_env",
    "policy_identity",
    "portable_fingerprint",
]
