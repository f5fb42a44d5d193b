"""Argument types and options shared by the ``dpl-aug`` subcommands, declared once.

The types turn the library's checks (:mod:`dpl_aug_env.validation`) into argparse errors, so a
bad value ends the command with one line before anything runs.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

from dpl_aug_env._registration import DEFAULT_ENV_ID
from dpl_aug_env.playback import MPC_PREVIEW
from dpl_aug_env.validation import SPEED_RANGE

if TYPE_CHECKING:
    from dpl_aug_env.playback import Playback


class HelpFormatter(argparse.HelpFormatter):
    """Shows each option's default after its help text (unless the text states it, or none)."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        default = action.default
        if (
            "default" in text
            or default in (None, False, argparse.SUPPRESS)
            or not action.option_strings
        ):
            return text
        shown = " ".join(map(str, default)) if isinstance(default, list) else default
        return f"{text} (default: {shown})".replace("%", "%%") if "%" not in text else text


def positive_int(text: str) -> int:
    """Parse an integer >= 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {text}")
    return value


def _number(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None


def positive_float(text: str) -> float:
    """Parse a finite number > 0."""
    value = _number(text)
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text}")
    return value


def non_negative_float(text: str) -> float:
    """Parse a finite number >= 0."""
    value = _number(text)
    if not (math.isfinite(value) and value >= 0):
        raise argparse.ArgumentTypeError(f"must be a finite number >= 0, got {text}")
    return value


def speed(text: str) -> float:
    """Parse a speed multiplier in :data:`dpl_aug_env.validation.SPEED_RANGE`."""
    value = _number(text)
    low, high = SPEED_RANGE
    if not (math.isfinite(value) and low <= value <= high):
        raise argparse.ArgumentTypeError(f"must be a speed in [{low:g}, {high:g}], got {text}")
    return value


def fraction(text: str) -> float:
    """Parse a number in [0, 1)."""
    value = _number(text)
    if not 0 <= value < 1:
        raise argparse.ArgumentTypeError(f"must be in [0, 1), got {text}")
    return value


def unit_fraction(text: str) -> float:
    """Parse a number in (0, 1]."""
    value = _number(text)
    if not 0 < value <= 1:
        raise argparse.ArgumentTypeError(f"must be in (0, 1], got {text}")
    return value


def existing_file(text: str) -> str:
    """Parse the path of a file that exists."""
    if not Path(text).expanduser().is_file():
        raise argparse.ArgumentTypeError(f"no such file: {text}")
    return text


def existing_checkpoint(text: str) -> str:
    """Parse the path of a checkpoint file, or a packaged one named as results name it."""
    if Path(text).expanduser().is_file():
        return text
    from dpl_aug_env.policies.identity import resolve_checkpoint

    try:
        return resolve_checkpoint(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"no such file: {text}") from None


def key_value(text: str) -> tuple[str, Any]:
    """Parse ``KEY=VALUE``, the value parsed as JSON when it can be (else kept as a string)."""
    key, sep, value = text.partition("=")
    if not sep or not key:
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE, got {text!r}")
    try:
        return key, json.loads(value)
    except json.JSONDecodeError:
        return key, value


def option_value(text: str) -> Any:
    """Parse an option's VALUE: int, float, bool (true/false), a JSON list or object, else str."""
    lowered = text.strip().lower()
    if lowered in ("true", "false"):
        return lowered == "true"
    if lowered in ("none", "null"):
        return None
    for parse in (int, float):
        try:
            return parse(text)
        except ValueError:
            pass
    if text.strip()[:1] in ("[", "{"):
        try:
            return json.loads(text)
        except json.JSONDecodeError:
            raise argparse.ArgumentTypeError(
                f"{text!r} is not a valid JSON list or object"
            ) from None
    return text


def smoother_option(text: str) -> tuple[str, Any]:
    """Parse ``--smoother-option KEY=VALUE`` (VALUE by :func:`option_value`)."""
    key, sep, value = text.partition("=")
    if not sep or not key.strip():
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE (e.g. solver=osqp), got {text!r}")
    return key.strip(), option_value(value)


def _add_smoother(p: argparse.ArgumentParser, default: str | None) -> None:
    what = "smoother of SpeedSmoothingWrapper (zoh, linear, minjerk, ruckig, mpc)"
    if default is None:
        what += "; default: linear when --speed is not 1, else the bare env"
    p.add_argument("--smoother", metavar="NAME", default=default, help=what)


def add_playback_options(
    p: argparse.ArgumentParser,
    *,
    default_smoother: str | None = None,
    default_speed: float = 1.0,
    speed_flag: bool = True,
    smoother_flag: bool = True,
) -> None:
    """Add ``--speed``, ``--smoother``, ``--preview`` and ``--smoother-option KEY=VALUE``.

    Parameters
    ----------
    p : argparse.ArgumentParser
        The subcommand's parser.
    default_smoother : str, optional
        The smoother without ``--smoother``; None: linear when ``--speed`` is not 1, else the
        bare env.
    default_speed : float, default 1.0
        The speed multiplier without ``--speed``.
    speed_flag, smoother_flag : bool, default True
        Whether to add ``--speed`` and ``--smoother`` (a command that runs several speeds or
        smoothers, as ``table1``, declares its own and takes ``--preview`` and
        ``--smoother-option`` from here).
    """
    if speed_flag:
        p.add_argument("--speed", type=speed, default=default_speed, help="speed multiplier")
    if smoother_flag:
        _add_smoother(p, default_smoother)
    p.add_argument(
        "--preview",
        type=positive_int,
        metavar="P",
        help=f"waypoints per step, the MPC's reference; default: {MPC_PREVIEW} for mpc "
        "(Table I's choice for the learned policy on v1), else 1",
    )
    p.add_argument(
        "--smoother-option",
        type=smoother_option,
        action="append",
        metavar="KEY=VALUE",
        help="option of the smoother, repeatable; VALUE is an int, a float, true/false, a JSON "
        "list or a string (e.g. solver=osqp, R1=1, mpc_joints=[0,1,2,3,4])",
    )


def preview_of(smoother: str | None, preview: int | None) -> int | None:
    """Return ``preview``, or the default of ``smoother`` (:data:`MPC_PREVIEW` for mpc)."""
    if preview is None and smoother == "mpc":
        return MPC_PREVIEW
    return preview


def smoother_options_of(args: argparse.Namespace) -> dict[str, Any]:
    """Return ``--smoother-option`` as a dict (later keys win)."""
    return dict(getattr(args, "smoother_option", None) or [])


def check_smoother_options(smoother: str, options: dict[str, Any]) -> None:
    """Build ``smoother`` once with ``options``, so that a bad option fails before any episode.

    Raises
    ------
    ValueError
        An option the smoother does not take (the message lists those it takes), or a bad
        value (e.g. an unknown QP backend, the message listing the installed ones).
    MissingDependencyError
        A backend or smoother dependency that is not installed (the message names the extra).
    """
    from dpl_aug_env.robot import N_ARM_JOINTS
    from dpl_aug_env.smoothing import make_smoother

    make_smoother(smoother, n_joints=N_ARM_JOINTS, **options)


def playback_from_args(
    args: argparse.Namespace, *, speed: float | None = None, smoother: str | None = None
) -> Playback | None:
    """Return the :class:`~dpl_aug_env.playback.Playback` of the parsed options, or None.

    The smoother options are checked here (the smoother is built once), so that a bad
    ``--smoother-option`` ends the command with one line before any progress bar or episode.

    Parameters
    ----------
    args : argparse.Namespace
        Parsed by a parser with :func:`add_playback_options`.
    speed, smoother : optional
        The speed and smoother of a command that fixes them (no ``--speed`` or ``--smoother``;
        e.g. ``demo`` plays the MPC at 2x); default: the parsed ``--speed`` and ``--smoother``.

    Raises
    ------
    ValueError
        As :meth:`Playback.resolve <dpl_aug_env.playback.Playback.resolve>`, or a bad option.
    """
    from dpl_aug_env.playback import Playback

    options = smoother_options_of(args)
    speed = getattr(args, "speed", 1.0) if speed is None else speed
    smoother = getattr(args, "smoother", None) if smoother is None else smoother
    playback = Playback.resolve(speed, smoother, preview_of(smoother, args.preview), options)
    if playback is not None:
        check_smoother_options(playback.smoother, dict(playback.options))
    return playback


def add_json(p: argparse.ArgumentParser, what: str = "the figures") -> None:
    """Add ``--json PATH``."""
    p.add_argument("--json", metavar="PATH", help=f"write {what} as JSON to PATH")


def add_checkpoint(p: argparse.ArgumentParser, *aliases: str) -> None:
    """Add ``--checkpoint CKPT`` (SARNN weights; checked to exist)."""
    p.add_argument(
        "--checkpoint",
        *aliases,
        dest="checkpoint",
        type=existing_checkpoint,
        metavar="CKPT",
        help="SARNN weights (.pt), or a packaged checkpoint as results name it "
        "(dpl_aug_env/policies/checkpoints/NAME); default: the packaged checkpoint of --env "
        "(v1: sarnn_garment_v1_points240.pt, v0: sarnn_garment_v0.pt)",
    )


def add_episodes(p: argparse.ArgumentParser, default: int, what: str = "episodes") -> None:
    """Add ``--episodes N``."""
    p.add_argument("--episodes", type=positive_int, default=default, help=what)


def add_seed(
    p: argparse.ArgumentParser, default: int = 0, what: str = "seed of the first episode"
) -> None:
    """Add ``--seed S``."""
    p.add_argument("--seed", type=int, default=default, help=what)


def add_workers(p: argparse.ArgumentParser) -> None:
    """Add ``--workers N`` (processes; results do not depend on it)."""
    p.add_argument(
        "--workers",
        type=positive_int,
        default=1,
        help="processes running episodes (the results are the same for any number)",
    )


def add_backend(p: argparse.ArgumentParser) -> None:
    """Add ``--backend {process,ray}`` (where the episodes run; results do not depend on it)."""
    from dpl_aug_env.rollout import BACKENDS, RAY_INSTALL_HINT

    p.add_argument(
        "--backend",
        choices=BACKENDS,
        default="process",
        help="process pool (default) or Ray tasks: a local Ray instance of --workers CPUs, or "
        f"the running cluster (RAY_ADDRESS); the results are the same ({RAY_INSTALL_HINT})",
    )


def env_id(text: str) -> str:
    """Parse a registered Gymnasium env id (the message lists the package's own)."""
    import gymnasium as gym

    from dpl_aug_env._registration import ENV_IDS, register_envs

    register_envs()
    if text not in gym.registry:
        raise argparse.ArgumentTypeError(
            f"unknown env id {text!r}; registered ids: {', '.join(ENV_IDS)}"
        )
    return text


def add_env(p: argparse.ArgumentParser, default: str = DEFAULT_ENV_ID, what: str = "") -> None:
    """Add ``--env ID`` (checked to be registered)."""
    p.add_argument(
        "--env", type=env_id, default=default, metavar="ID", help=what or "Gymnasium env id"
    )


def add_appearance(p: argparse.ArgumentParser) -> None:
    """Add ``--appearance {default,train,heldout}`` (the room of v1's episodes)."""
    from dpl_aug_env.envs.appearance import APPEARANCES

    p.add_argument(
        "--appearance",
        choices=sorted(APPEARANCES),
        default="default",
        help="the room around the task (v1): default is v1's one room; train and heldout draw "
        "the floor, the washer's colour, the light and the camera's pose per reset from two "
        "disjoint sets (docs/environment.md#appearance)",
    )


def appearance_kwargs(args: argparse.Namespace) -> dict[str, Any]:
    """``{"appearance": NAME}`` for ``gym.make``, or nothing for the default room.

    Raises
    ------
    ValueError
        A room other than the default asked of an env that has no appearance option.
    """
    name = getattr(args, "appearance", "default")
    if name == "default":
        return {}
    import gymnasium as gym
    from gymnasium.envs.registration import load_env_creator

    from dpl_aug_env.envs.garment_pick_place_v1 import GarmentPickPlaceV1Env

    entry = gym.spec(args.env).entry_point
    target = load_env_creator(entry) if isinstance(entry, str) else entry
    if not (isinstance(target, type) and issubclass(target, GarmentPickPlaceV1Env)):
        raise ValueError(
            f"--appearance {name} needs an env with rooms to draw "
            f"(dpl_aug_env/GarmentPickPlace-v1); {args.env} has only its own"
        )
    return {"appearance": name}


def add_policy(p: argparse.ArgumentParser, default: str = "expert") -> None:
    """Add ``--policy NAME`` (one of :data:`dpl_aug_env.policies.factory.POLICIES`)."""
    from dpl_aug_env.policies.factory import POLICIES

    p.add_argument("--policy", choices=POLICIES, default=default, help="policy to run")


def add_garment_resolution(p: argparse.ArgumentParser) -> None:
    """Add ``--garment-resolution N``."""
    p.add_argument(
        "--garment-resolution", type=positive_int, default=9, help="cloth vertices per side"
    )


def write_json(
    path: str | None,
    payload: dict[str, Any],
    quiet: bool = False,
    *,
    args: argparse.Namespace | None = None,
    env_id: str | None = None,
    checkpoint: str | None = None,
) -> None:
    """Write ``payload`` to ``path`` (if given) atomically, and say so unless ``quiet``.

    The file carries a ``provenance`` block (:mod:`dpl_aug_env.provenance`) with the command,
    the env id and the SHA-256 of the checkpoint used. ``args`` supplies them when the others
    are None: ``--env``, and ``--checkpoint`` (``--init``, ``--attention-init`` for training);
    for a default checkpoint the payload's own ``checkpoint_sha256`` is used.
    """
    if path is None:
        return
    if args is not None:
        env_id = env_id if env_id is not None else getattr(args, "env", None)
        for name in ("checkpoint", "init", "attention_init"):
            if checkpoint is None:
                checkpoint = getattr(args, name, None)
    from dpl_aug_env._jsonio import write_json as write

    target = write(path, payload, env_id=env_id, checkpoint=checkpoint)
    if not quiet:
        print(f"wrote {target}")


def load_previous(path: str | None, overwrite: bool) -> dict[str, Any] | None:
    """Return the earlier result at ``path`` that a rerun resumes, or None.

    None without ``path``, with ``overwrite``, or when nothing is there yet.

    Raises
    ------
    ValueError
        The file is not readable JSON (the message suggests ``--overwrite``).
    """
    if path is None or overwrite or not Path(path).exists():
        return None
    try:
        return json.loads(Path(path).read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise ValueError(f"{path} is not readable JSON ({error}); pass --overwrite") from None


def check_policy_checkpoint(args: argparse.Namespace) -> None:
    """Refuse ``--checkpoint`` with a policy that has no weights."""
    if (
        getattr(args, "checkpoint", None) is not None
        and getattr(args, "policy", "sarnn") != "sarnn"
    ):
        raise ValueError(
            f"--checkpoint is for --policy sarnn; policy {args.policy!r} has no weights"
        )
