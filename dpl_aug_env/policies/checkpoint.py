"""SARNN checkpoints: weights, model config, joint normalisation and training metadata.

A checkpoint is a ``torch.save`` of a plain dict (tensors, numbers, strings, lists, dicts), so
it loads with ``torch.load(weights_only=True)``: no pickled code runs on load. Layout::

    {"format": "dpl_aug_env.sarnn", "version": 1,
     "model_config": {...},            # SARNNConfig.to_dict()
     "state_dict": {name: tensor},
     "normalization": {"low": [...], "high": [...]},   # per joint, physical units
     "metadata": {...}}                # training: data, epochs, seed, losses, wall time, ...
"""

from __future__ import annotations

import hashlib
import json
import os
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from dpl_aug_env._registration import DEFAULT_ENV_ID, V0_ENV_ID, V0_SMOOTH_ENV_ID, V1_ENV_ID
from dpl_aug_env.policies.normalization import JointNormalizer
from dpl_aug_env.policies.sarnn import SARNN, SARNNConfig

FORMAT = "dpl_aug_env.sarnn"
VERSION = 1
CHECKPOINT_DIR = Path(__file__).resolve().parent / "checkpoints"
PACKAGED_CHECKPOINTS: dict[str, str] = {
    V0_ENV_ID: "sarnn_garment_v0.pt",
    V0_SMOOTH_ENV_ID: "sarnn_garment_v0.pt",
    V1_ENV_ID: "sarnn_garment_v1_points240.pt",
}
"""The packaged checkpoint (file name in :data:`CHECKPOINT_DIR`) each env id defaults to."""
RETIRED_CHECKPOINTS: dict[str, str] = dict.fromkeys(
    (
        "sarnn_garment_v0_2x.pt",
        "sarnn_garment_v0_40demos.pt",
        "sarnn_garment_v1.pt",
        "sarnn_garment_v1_points.pt",
        "sarnn_garment_v1_points160.pt",
        "sarnn_garment_v1_supervised.pt",
    ),
    "bf52335",
)
"""Checkpoints the package shipped before, with the last commit that holds them."""
MANIFEST_PATH = CHECKPOINT_DIR / "manifest.json"
"""What each packaged checkpoint is: its env id, SHA-256, commands and headline figure."""
MANIFEST_FORMAT = "dpl_aug_env.checkpoints"
_MANIFEST_FIELDS: dict[str, type | tuple[type, ...]] = {
    "name": str,
    "env_id": str,
    "sha256": str,
    "role": str,
    "commands": list,
    "commands_as_run": (list, type(None)),
    "wall_time_min": dict,
    "headline": dict,
}
_COMPILED_PREFIX = "_orig_mod."


class CheckpointError(ValueError):
    """A file is not a usable SARNN checkpoint (corrupt, another format, or mismatched)."""


@dataclass
class Checkpoint:
    """A loaded checkpoint.

    Attributes
    ----------
    model_config : SARNNConfig
        Architecture.
    state_dict : dict of str to torch.Tensor
        Weights, checked against ``model_config``.
    normalizer : JointNormalizer
        Per-joint bounds of the training data.
    metadata : dict
        Training metadata (free-form, plain values).
    path : pathlib.Path or None
        Where it was loaded from.
    """

    model_config: SARNNConfig
    state_dict: dict[str, torch.Tensor]
    normalizer: JointNormalizer
    metadata: dict[str, Any] = field(default_factory=dict)
    path: Path | None = None

    @property
    def env_id(self) -> str | None:
        """The env id the training data were recorded on, or None when unrecorded or mixed.

        ``metadata["env_id"]``, else the single entry of ``metadata["data"]["env_ids"]``.
        """
        recorded = self.metadata.get("env_id")
        if recorded:
            return str(recorded)
        data = self.metadata.get("data")
        env_ids = set(data.get("env_ids") or ()) if isinstance(data, dict) else set()
        return env_ids.pop() if len(env_ids) == 1 else None

    def check_env_id(self, env_id: str | None) -> None:
        """Warn (``UserWarning``) when this checkpoint was trained on another env than ``env_id``.

        Silent when either id is unknown.
        """
        trained = self.env_id
        if trained is not None and env_id is not None and trained != env_id:
            where = f" {self.path}" if self.path else ""
            warnings.warn(
                f"the SARNN checkpoint{where} was trained on {trained} and is used on {env_id}: "
                f"its figures there measure transfer, not the policy it was trained to be",
                UserWarning,
                stacklevel=2,
            )

    def build_model(self) -> SARNN:
        """Return a :class:`SARNN` with these weights, in eval mode."""
        model = SARNN(self.model_config)
        model.load_state_dict(self.state_dict)
        return model.eval()


class ManifestError(ValueError):
    """The checkpoint manifest is missing, malformed, or disagrees with the packaged files."""


@dataclass(frozen=True)
class PackagedCheckpoint:
    """One entry of the manifest (:data:`MANIFEST_PATH`): a checkpoint the package ships.

    Attributes
    ----------
    name : str
        File name in :data:`CHECKPOINT_DIR`.
    env_id : str
        The env id its training data were recorded on.
    sha256 : str
        SHA-256 of the file (64 lower-case hex digits).
    role : str
        What the package uses it for.
    commands : list of str
        The commands that make it, in order (with this version of the package).
    commands_as_run : list of str or None
        The commands as they were run when it was made, where they differ; None: the same.
    wall_time_min : dict of str to float or None
        Measured wall time of each step [min] (None: not measured).
    headline : dict
        Its headline figure: ``text``, the ``result_file`` it comes from (relative to the
        repository's root), the ``key`` of the value in that JSON (dot-separated, list indices
        as numbers) and the ``value``.
    notes : str
        Anything the commands do not say.
    """

    name: str
    env_id: str
    sha256: str
    role: str
    commands: list[str]
    commands_as_run: list[str] | None
    wall_time_min: dict[str, float | None]
    headline: dict[str, Any]
    notes: str = ""

    @property
    def path(self) -> Path:
        """Where the file is (:data:`CHECKPOINT_DIR` / :attr:`name`)."""
        return CHECKPOINT_DIR / self.name

    def verify(self) -> Path:
        """Check that the file exists and that its SHA-256 is the manifest's; return its path.

        Raises
        ------
        ManifestError
            The file is missing or its bytes differ from those the manifest records.
        """
        if not self.path.is_file():
            raise ManifestError(f"the manifest lists {self.name}, but {self.path} is missing")
        found = file_sha256(self.path)
        if found != self.sha256:
            raise ManifestError(
                f"{self.path}: SHA-256 {found} differs from the manifest's {self.sha256} (the "
                "file changed: record the new file in the manifest with its commands and figure)"
            )
        return self.path


def file_sha256(path: str | Path) -> str:
    """Return the SHA-256 of a file's bytes (64 lower-case hex digits)."""
    digest = hashlib.sha256()
    with open(path, "rb") as file:
        for block in iter(lambda: file.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _manifest_entry(entry: Any, where: str) -> PackagedCheckpoint:
    if not isinstance(entry, dict):
        raise ManifestError(f"{where}: an entry must be an object, got {type(entry).__name__}")
    label = f"{where}: entry {entry.get('name', '?')!r}"
    missing = [key for key in _MANIFEST_FIELDS if key not in entry]
    if missing:
        raise ManifestError(f"{label} lacks {missing} (required: {list(_MANIFEST_FIELDS)})")
    for key, kind in _MANIFEST_FIELDS.items():
        if not isinstance(entry[key], kind):
            found = type(entry[key]).__name__
            raise ManifestError(f"{label}: {key!r} has the wrong type ({found})")
    sha = entry["sha256"]
    if len(sha) != 64 or any(c not in "0123456789abcdef" for c in sha):
        raise ManifestError(f"{label}: sha256 must be 64 lower-case hex digits, got {sha!r}")
    if not entry["name"].endswith(".pt") or "/" in entry["name"]:
        raise ManifestError(f"{label}: name must be a .pt file name in {CHECKPOINT_DIR.name}/")
    headline = entry["headline"]
    for key in ("text", "result_file", "key", "value"):
        if key not in headline:
            raise ManifestError(f"{label}: headline lacks {key!r} (text, result_file, key, value)")
    known = set(_MANIFEST_FIELDS) | {"notes"}
    return PackagedCheckpoint(**{k: v for k, v in entry.items() if k in known})


def load_manifest(path: str | Path | None = None) -> dict[str, PackagedCheckpoint]:
    """Read and check the checkpoint manifest; return its entries by file name.

    Parameters
    ----------
    path : str or pathlib.Path, optional
        The manifest; default :data:`MANIFEST_PATH`.

    Raises
    ------
    ManifestError
        The file is missing or not JSON, another format, an entry lacks a field or has one of
        the wrong type, or two entries share a name. (The files themselves are checked by
        :meth:`PackagedCheckpoint.verify`.)
    """
    path = Path(path) if path is not None else MANIFEST_PATH
    try:
        payload = json.loads(path.read_text())
    except FileNotFoundError as error:
        raise ManifestError(f"no checkpoint manifest at {path}") from error
    except json.JSONDecodeError as error:
        raise ManifestError(f"{path} is not valid JSON: {error}") from error
    if not isinstance(payload, dict) or payload.get("format") != MANIFEST_FORMAT:
        raise ManifestError(f"{path} is not a checkpoint manifest (format {MANIFEST_FORMAT!r})")
    entries = payload.get("checkpoints")
    if not isinstance(entries, list):
        raise ManifestError(f"{path}: 'checkpoints' must be a list of entries")
    out: dict[str, PackagedCheckpoint] = {}
    for raw in entries:
        entry = _manifest_entry(raw, str(path))
        if entry.name in out:
            raise ManifestError(f"{path}: {entry.name} is listed twice")
        out[entry.name] = entry
    return out


def packaged_checkpoints() -> tuple[PackagedCheckpoint, ...]:
    """Return the manifest's entries (:func:`load_manifest`), in its order."""
    return tuple(load_manifest().values())


def packaged_checkpoint(name: str) -> PackagedCheckpoint:
    """Return the manifest entry of one packaged checkpoint, its file checked against it.

    Parameters
    ----------
    name : str
        File name in :data:`CHECKPOINT_DIR`, e.g. ``"sarnn_garment_v1_fast.pt"``.

    Raises
    ------
    ManifestError
        No entry of that name (the message lists the packaged ones), or the file is missing
        or differs from its entry's SHA-256.
    """
    manifest = load_manifest()
    entry = manifest.get(name)
    if entry is None:
        raise ManifestError(
            f"no packaged checkpoint {name!r} in the manifest; packaged: {', '.join(manifest)}"
        )
    entry.verify()
    return entry


def default_checkpoint_path(env_id: str | None = None) -> Path:
    """Return the packaged checkpoint (in ``policies/checkpoints``) trained for ``env_id``.

    Parameters
    ----------
    env_id : str, optional
        A garment env id of :data:`PACKAGED_CHECKPOINTS`; default
        :data:`dpl_aug_env._registration.DEFAULT_ENV_ID`.

    Raises
    ------
    ValueError
        For an env id no packaged checkpoint was trained on (the message lists those that have
        one).
    """
    env_id = DEFAULT_ENV_ID if env_id is None else env_id
    name = PACKAGED_CHECKPOINTS.get(env_id)
    if name is None:
        raise ValueError(
            f"no packaged SARNN checkpoint for {env_id!r}; packaged ones are for "
            f"{', '.join(PACKAGED_CHECKPOINTS)}: pass a checkpoint path for other envs"
        )
    return CHECKPOINT_DIR / name


def plain_values(value: Any) -> Any:
    """Convert metadata to types ``torch.load(weights_only=True)`` accepts (lists for tuples)."""
    if isinstance(value, dict):
        return {str(k): plain_values(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [plain_values(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    if value is None:
        return None
    for kind in (bool, int, float, str):  # exact types: e.g. torch's version string is a subclass
        if isinstance(value, kind):
            return kind(value)
    if isinstance(value, torch.Tensor):
        return value.detach().cpu().clone()
    raise TypeError(f"cannot store {type(value).__name__} in checkpoint metadata")


def save_checkpoint(
    path: str | Path,
    model: SARNN,
    normalizer: JointNormalizer,
    metadata: dict[str, Any] | None = None,
) -> Path:
    """Write a checkpoint atomically (a temporary file, then a rename).

    Parameters
    ----------
    path : str or pathlib.Path
        Output file; parent folders are created.
    model : SARNN
        The model (its config and weights are stored).
    normalizer : JointNormalizer
        The joint normalisation the model was trained with.
    metadata : dict, optional
        Plain values (numbers, strings, lists, dicts, numpy arrays).

    Returns
    -------
    pathlib.Path
        The path written.
    """
    if normalizer.dim != model.config.joint_dim:
        raise ValueError(
            f"normaliser has {normalizer.dim} joints, the model {model.config.joint_dim}"
        )
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {
        "format": FORMAT,
        "version": VERSION,
        "model_config": model.config.to_dict(),
        "state_dict": {
            k: v.detach().cpu().contiguous().clone() for k, v in model.state_dict().items()
        },
        "normalization": normalizer.to_dict(),
        "metadata": plain_values(metadata or {}),
    }
    return atomic_torch_save(payload, path)


def atomic_torch_save(payload: Any, path: str | Path) -> Path:
    """``torch.save`` to a temporary file beside ``path``, then rename it: never half written."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        torch.save(payload, tmp)
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def _check_state_dict(config: SARNNConfig, state: dict[str, Any], where: str) -> None:
    expected = {k: tuple(v.shape) for k, v in SARNN(config).state_dict().items()}
    found = {k: tuple(v.shape) for k, v in state.items() if isinstance(v, torch.Tensor)}
    problems = []
    not_tensors = sorted(k for k, v in state.items() if not isinstance(v, torch.Tensor))
    if not_tensors:
        problems.append(f"not tensors: {not_tensors}")
    missing = sorted(set(expected) - set(found) - set(not_tensors))
    unexpected = sorted(set(found) - set(expected))
    if missing:
        problems.append(f"missing: {missing}")
    if unexpected:
        problems.append(f"unexpected: {unexpected}")
    wrong = [
        f"{k} {found[k]} (expected {expected[k]})"
        for k in sorted(set(expected) & set(found))
        if found[k] != expected[k]
    ]
    if wrong:
        problems.append(f"wrong shapes: {', '.join(wrong)}")
    if problems:
        raise CheckpointError(
            f"{where}: weights do not match the SARNN config {config.to_dict()}: "
            + "; ".join(problems)
        )
    bad = sorted(k for k, v in state.items() if not bool(torch.isfinite(v).all()))
    if bad:
        raise CheckpointError(f"{where}: weights contain NaN or inf: {bad}")


def load_checkpoint(path: str | Path | None = None) -> Checkpoint:
    """Load and validate a checkpoint safely (``torch.load(weights_only=True)``).

    Parameters
    ----------
    path : str or pathlib.Path, optional
        The file; the default env's packaged checkpoint (:func:`default_checkpoint_path`) if
        omitted.

    Raises
    ------
    FileNotFoundError
        No such file.
    CheckpointError
        The file is corrupt or not a torch file, is another format or a newer version, or its
        weights do not match its model config (names, shapes, finiteness), or its
        normalisation does not match the joint count.
    """
    path = Path(path) if path is not None else default_checkpoint_path()
    if not path.is_file():
        hint = ""
        if path.parent == CHECKPOINT_DIR and path.name in PACKAGED_CHECKPOINTS.values():
            hint = " (the packaged checkpoint is missing: train one, see docs/checkpoints.md)"
        elif path.parent.resolve() == CHECKPOINT_DIR and path.name in RETIRED_CHECKPOINTS:
            commit = RETIRED_CHECKPOINTS[path.name]
            hint = (
                f" (no longer packaged; restore it with git show {commit}:dpl_aug_env/policies/"
                f"checkpoints/{path.name} > {path}, see docs/checkpoints.md)"
            )
        raise FileNotFoundError(f"no SARNN checkpoint at {path}{hint}")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:
        lines = str(error).strip().splitlines()
        detail = f"{type(error).__name__}: {lines[0][:200]}" if lines else type(error).__name__
        if path.stat().st_size == 0:
            detail = "the file is empty"
        raise CheckpointError(
            f"{path} is not a readable SARNN checkpoint (corrupt, truncated, or not saved by "
            f"dpl_aug_env): {detail}"
        ) from error
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        kind = payload.get("format") if isinstance(payload, dict) else type(payload).__name__
        raise CheckpointError(
            f"{path} is not a SARNN checkpoint of dpl_aug_env (format {kind!r}, expected "
            f"{FORMAT!r}); a bare state_dict is not enough: it lacks the config and normalisation"
        )
    version = payload.get("version")
    if not isinstance(version, int) or version > VERSION:
        raise CheckpointError(
            f"{path}: checkpoint version {version!r} is not supported (this code reads <= "
            f"{VERSION})"
        )
    for key in ("model_config", "state_dict", "normalization"):
        if not isinstance(payload.get(key), dict):
            raise CheckpointError(f"{path}: checkpoint lacks its {key!r} entry")
    try:
        config = SARNNConfig.from_dict(payload["model_config"])
    except (TypeError, ValueError) as error:
        raise CheckpointError(f"{path}: invalid model config: {error}") from error
    state = {k.removeprefix(_COMPILED_PREFIX): v for k, v in payload["state_dict"].items()}
    _check_state_dict(config, state, str(path))
    try:
        normalizer = JointNormalizer.from_dict(payload["normalization"])
    except (KeyError, TypeError, ValueError) as error:
        raise CheckpointError(f"{path}: invalid normalisation: {error}") from error
    if normalizer.dim != config.joint_dim:
        raise CheckpointError(
            f"{path}: normalisation has {normalizer.dim} joints, the model {config.joint_dim}"
        )
    metadata = payload.get("metadata") or {}
    if not isinstance(metadata, dict):
        raise CheckpointError(f"{path}: metadata must be a dict")
    return Checkpoint(config, state, normalizer, metadata, path)
