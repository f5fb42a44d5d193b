"""Minari storage of collected episodes: creation, resume, repair and one-episode appends.

Layout of a dataset ``ID`` under a root directory ``ROOT`` (the directory to use as
``MINARI_DATASETS_PATH``)::

    ROOT/ID/data/metadata.json     Minari's dataset metadata; ours under the key "dpl_aug_env"
    ROOT/ID/data/main_data.hdf5    Minari's episodes (HDF5, pixels stored raw: no JPEG)
    ROOT/ID/collection.json        the collection ledger: every attempt resolved so far
    ROOT/ID/.staging/              finished episodes waiting for an earlier one (parallel runs)

Guarantees (the "nothing lost" rules):

* A dataset appears at ``ROOT/ID`` complete or not at all: it is created in a hidden temporary
  directory under ``ROOT`` (metadata and ledger included) and renamed into place.
* Episodes are appended one at a time, in attempt order, with SIGINT and SIGTERM deferred until
  the append (episode data, then its metadata) is done. An episode group that a hard kill left
  half written (no episode metadata, or beyond Minari's episode count) is removed when the
  collection is resumed, and its attempt runs again.
* An episode that finished before an earlier one (parallel runs) is written to ``.staging/``
  atomically (temporary file, then rename) and reused on resume.
* Only a dataset written by this package with the same collection settings is resumed; anything
  else at the output path is an error unless ``overwrite`` is asked for.

A hard kill (SIGKILL, power loss) during the milliseconds of an HDF5 write can still leave the
HDF5 file unreadable; :func:`open_dataset` then reports it as corrupt.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import shutil
import signal
import tempfile
import threading
import warnings
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dpl_aug_env._registration import DEFAULT_ENV_ID, V0_ENV_ID, V1_ENV_ID

DEMOS_DATASET_IDS: dict[str, str] = {
    V0_ENV_ID: "dpl_aug_env/demos-v0",
    V1_ENV_ID: "dpl_aug_env/demos-v1",
}
"""The dataset id ``dpl-aug demos`` writes each garment env's demonstrations under."""
DEMOS_DATASET_ID = DEMOS_DATASET_IDS[DEFAULT_ENV_ID]
"""The default env's demonstrations: what ``dpl-aug train`` reads unless told otherwise."""


def demos_dataset_id(env_id: str) -> str:
    """Return the dataset id of ``env_id``'s demonstrations.

    :data:`DEMOS_DATASET_IDS` for the garment envs; for another id ``namespace/Name-vN``,
    ``dpl_aug_env/name-demos-vN``.
    """
    known = DEMOS_DATASET_IDS.get(env_id)
    if known is not None:
        return known
    name, _, version = env_id.rpartition("/")[2].rpartition("-v")
    if not name or not version.isdigit():
        raise ValueError(f"env id {env_id!r} is not of the form [namespace/]Name-vN")
    return f"dpl_aug_env/{name.lower()}-demos-v{version}"


METADATA_KEY = "dpl_aug_env"
"""Key of this package's part of Minari's dataset metadata."""
LEDGER_FILE = "collection.json"
STAGING_DIR = ".staging"
FORMAT_VERSION = 1
"""Version of the layout written here (dataset metadata ``dpl_aug_env.format``)."""

_MINARI_NOISE = (
    r"`code_permalink` is set to None",
    r"`author_email` is set to None",
    r"`eval_env` is set to None",
)


class DatasetError(ValueError):
    """A dataset that is missing, corrupt, or not the one expected (a ``ValueError``)."""


# ---------------------------------------------------------------------------------- paths
def default_root() -> Path:
    """Minari's datasets directory: ``$MINARI_DATASETS_PATH`` or ``~/.minari/datasets``."""
    value = os.environ.get("MINARI_DATASETS_PATH")
    return Path(value) if value else Path.home() / ".minari" / "datasets"


def resolve_root(root: str | os.PathLike | None) -> Path:
    """Return the absolute root directory of the datasets (see :func:`default_root`).

    Raises
    ------
    DatasetError
        If the path exists and is not a directory.
    """
    path = Path(root).expanduser() if root is not None else default_root()
    path = path.absolute()
    if path.exists() and not path.is_dir():
        raise DatasetError(f"dataset root {path} exists and is not a directory")
    return path


def check_dataset_id(dataset_id: str) -> str:
    """Check a Minari dataset id ``(namespace/)name-vN`` and return it.

    Raises
    ------
    DatasetError
        If the id is malformed or has no ``-vN`` version suffix.
    """
    from minari.dataset.minari_dataset import DATASET_ID_RE

    if not isinstance(dataset_id, str) or DATASET_ID_RE.fullmatch(dataset_id) is None:
        raise DatasetError(
            f"malformed dataset id {dataset_id!r}: use (namespace/)name-vN, "
            "e.g. 'dpl_aug_env/demos-v0'"
        )
    if DATASET_ID_RE.fullmatch(dataset_id).group("version") is None:
        raise DatasetError(f"dataset id {dataset_id!r} needs a version suffix such as '-v0'")
    return dataset_id


def dataset_path(root: str | os.PathLike | None, dataset_id: str) -> Path:
    """Directory of a dataset: ``ROOT/ID`` (Minari's files are in its ``data`` folder)."""
    return resolve_root(root) / check_dataset_id(dataset_id)


@contextlib.contextmanager
def minari_root(root: Path) -> Iterator[None]:
    """Point Minari at ``root`` (``MINARI_DATASETS_PATH``) for the duration of the block."""
    before = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(root)
    try:
        yield
    finally:
        if before is None:
            os.environ.pop("MINARI_DATASETS_PATH", None)
        else:
            os.environ["MINARI_DATASETS_PATH"] = before


def local_dataset_ids(root: Path) -> list[str]:
    """Ids of the datasets under ``root`` (directories holding ``data/metadata.json``)."""
    if not root.is_dir():
        return []
    found = [p.parent.parent.relative_to(root).as_posix() for p in root.rglob("data/metadata.json")]
    return sorted(i for i in found if not any(part.startswith(".") for part in i.split("/")))


# ---------------------------------------------------------------------------------- reading
def _read_json(path: Path, what: str) -> dict[str, Any]:
    try:
        value = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise DatasetError(f"{what} {path} is unreadable or corrupt: {error}") from error
    if not isinstance(value, dict):
        raise DatasetError(f"{what} {path} is corrupt: not a JSON object")
    return value


def open_dataset(dataset_id: str, root: str | os.PathLike | None = None):
    """Open a Minari dataset under ``root`` with clear errors.

    Parameters
    ----------
    dataset_id : str
        ``(namespace/)name-vN``.
    root : path, optional
        The datasets directory (default: :func:`default_root`).

    Returns
    -------
    minari.MinariDataset

    Raises
    ------
    DatasetError
        If the dataset does not exist (the message lists those that do), or its metadata or
        HDF5 file is unreadable.
    """
    import h5py
    from minari import MinariDataset

    base = resolve_root(root)
    path = base / check_dataset_id(dataset_id)
    data = path / "data"
    if not data.is_dir():
        known = local_dataset_ids(base)
        raise DatasetError(
            f"no dataset {dataset_id!r} in {base}"
            + (f"; datasets there: {', '.join(known)}" if known else " (it holds no dataset)")
        )
    metadata_file = data / "metadata.json"
    if not metadata_file.is_file():
        raise DatasetError(f"{data} holds no metadata.json: not a Minari dataset, or corrupt")
    _read_json(metadata_file, "dataset metadata")
    main = data / "main_data.hdf5"
    try:
        with h5py.File(main, "r") as file:
            list(file.keys())
        return MinariDataset(data)
    except DatasetError:
        raise
    except Exception as error:
        raise DatasetError(f"dataset {dataset_id!r} at {path} is corrupt: {error}") from error


def package_metadata(dataset) -> dict[str, Any]:
    """Return this package's part of a dataset's metadata (``metadata["dpl_aug_env"]``).

    Raises
    ------
    DatasetError
        If the dataset was not written by :mod:`dpl_aug_env.data`.
    """
    value = dataset.storage.metadata.get(METADATA_KEY)
    if not isinstance(value, dict):
        raise DatasetError(
            f"dataset {dataset.spec.dataset_id!r} was not written by dpl_aug_env.data "
            f"(no {METADATA_KEY!r} metadata)"
        )
    return value


def episode_metadata(dataset, episode_ids: Any = None) -> list[dict[str, Any]]:
    """Per-episode metadata (seed, speed, smoother, success, ...), nested as it was written.

    Parameters
    ----------
    dataset : minari.MinariDataset
    episode_ids : iterable of int, optional
        Default: every episode of the dataset.
    """
    ids = dataset.episode_indices if episode_ids is None else list(episode_ids)
    return [_from_attrs(m) for m in dataset.storage.get_episode_metadata(ids)]


# ---------------------------------------------------------------------------------- attrs
def flatten_attrs(metadata: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Flatten a JSON-ready dict into HDF5 attributes with ``/``-joined keys.

    Nested dicts become ``parent/child`` keys (Minari unflattens them when reading); ``None`` is
    left out; lists of numbers or booleans become arrays; other lists are stored as JSON text
    under ``key#json``.
    """
    out: dict[str, Any] = {}
    for key, value in metadata.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(flatten_attrs(value, f"{name}/"))
        elif value is None:
            continue
        elif isinstance(value, bool | int | float | str | np.generic):
            out[name] = value
        elif isinstance(value, list | tuple | np.ndarray):
            array = np.asarray(value)
            if array.size and array.dtype.kind in "biuf":
                out[name] = array
            else:
                out[f"{name}#json"] = json.dumps(_jsonable(value))
        else:
            raise TypeError(f"metadata {name!r} is not JSON-ready: {type(value).__name__}")
    return out


def _from_attrs(value: Any) -> Any:
    if isinstance(value, dict):
        out = {}
        for key, item in value.items():
            if key.endswith("#json"):
                out[key[: -len("#json")]] = json.loads(item)
            else:
                out[key] = _from_attrs(item)
        return out
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return value


def _jsonable(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def fingerprint_digest(fingerprint: Mapping[str, Any]) -> str:
    """SHA-256 of a collection fingerprint (canonical JSON)."""
    text = json.dumps(_jsonable(fingerprint), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


# ---------------------------------------------------------------------------------- records
@dataclass
class EpisodeRecord:
    """One collected attempt, already resampled to the dataset period.

    Attributes
    ----------
    attempt : int
        Index of the attempt in the collection (seed = first seed + attempt).
    seed : int
        Seed of ``env.reset`` (and of the policy).
    success : bool
        ``info["is_success"]`` at the end of the episode.
    observations : dict of numpy.ndarray
        Per observation key, shape (T + 1, ...): the frames on the dataset grid.
    actions : numpy.ndarray
        (T, 9) float32: the arm setpoint [rad] and gripper target [m] sent at the end of each
        dataset step.
    rewards : numpy.ndarray
        (T,) float64: the env's rewards summed over each dataset step.
    terminations, truncations : numpy.ndarray
        (T,) bool; only the last entry can be True.
    infos : dict
        Arrays aligned with the observations (T + 1,), plus the dense logs (see
        :mod:`dpl_aug_env.data.collect`).
    metadata : dict
        JSON-ready episode metadata.
    wall_time_s : float
        Wall-clock time of the rollout [s] (not stored in the dataset).
    """

    attempt: int
    seed: int
    success: bool
    observations: dict[str, np.ndarray]
    actions: np.ndarray
    rewards: np.ndarray
    terminations: np.ndarray
    truncations: np.ndarray
    infos: dict[str, Any]
    metadata: dict[str, Any] = field(default_factory=dict)
    wall_time_s: float = 0.0

    @property
    def dataset_steps(self) -> int:
        """Number of dataset steps T."""
        return len(self.rewards)

    def summary(self) -> dict[str, Any]:
        """Return the ledger entry of this attempt (without its outcome)."""
        return {
            "attempt": self.attempt,
            "seed": self.seed,
            "success": bool(self.success),
            "dataset_steps": self.dataset_steps,
            "policy_steps": self.metadata.get("policy_steps"),
            "task_time_s": self.metadata.get("task_time_s"),
        }

    def to_buffer(self):
        """Return a ``minari.data_collector.EpisodeBuffer`` holding this episode."""
        from minari.data_collector import EpisodeBuffer

        return EpisodeBuffer(
            seed=int(self.seed),
            observations=self.observations,
            actions=self.actions,
            rewards=self.rewards,
            terminations=self.terminations,
            truncations=self.truncations,
            infos=self.infos,
        )

    # Staging: a flat .npz file (no pickle), metadata as JSON text.
    def save(self, path: Path, digest: str) -> None:
        """Write the record to ``path`` atomically (temporary file, then rename)."""
        arrays: dict[str, np.ndarray] = {}
        _flatten_arrays(self.observations, "observations/", arrays)
        _flatten_arrays(self.infos, "infos/", arrays)
        for name in ("actions", "rewards", "terminations", "truncations"):
            arrays[name] = getattr(self, name)
        header = {
            "attempt": self.attempt,
            "seed": self.seed,
            "success": bool(self.success),
            "metadata": _jsonable(self.metadata),
            "wall_time_s": self.wall_time_s,
            "fingerprint": digest,
        }
        arrays["header"] = np.array(json.dumps(header))
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        with open(tmp, "wb") as file:
            np.savez(file, **arrays)
            file.flush()
            os.fsync(file.fileno())
        os.replace(tmp, path)

    @classmethod
    def load(cls, path: Path) -> tuple[EpisodeRecord, str]:
        """Read a staged record; returns it and the fingerprint digest it was written for."""
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
        header = json.loads(str(arrays.pop("header")))
        nested = _unflatten_arrays(arrays)
        record = cls(
            attempt=int(header["attempt"]),
            seed=int(header["seed"]),
            success=bool(header["success"]),
            observations=nested["observations"],
            actions=nested["actions"],
            rewards=nested["rewards"],
            terminations=nested["terminations"],
            truncations=nested["truncations"],
            infos=nested.get("infos", {}),
            metadata=header["metadata"],
            wall_time_s=float(header["wall_time_s"]),
        )
        return record, header["fingerprint"]


def _flatten_arrays(tree: Mapping[str, Any], prefix: str, out: dict[str, np.ndarray]) -> None:
    for key, value in tree.items():
        if isinstance(value, Mapping):
            _flatten_arrays(value, f"{prefix}{key}/", out)
        else:
            out[f"{prefix}{key}"] = np.asarray(value)


def _unflatten_arrays(arrays: Mapping[str, np.ndarray]) -> dict[str, Any]:
    root: dict[str, Any] = {}
    for name, value in arrays.items():
        *parents, leaf = name.split("/")
        node = root
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = value
    return root


# ---------------------------------------------------------------------------------- signals
@contextlib.contextmanager
def deferred_signals() -> Iterator[None]:
    """Hold SIGINT and SIGTERM until the block ends, then deliver them (main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    received: list[int] = []

    def record(signum: int, frame: Any) -> None:
        received.append(signum)

    previous = {s: signal.signal(s, record) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        if received:
            signal.raise_signal(received[0])


def _atomic_write_json(path: Path, value: Any) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "w") as file:
        json.dump(_jsonable(value), file, indent=1)
        file.flush()
        os.fsync(file.fileno())
    os.replace(tmp, path)


# ---------------------------------------------------------------------------------- writer
class DatasetWriter:
    """Create or resume one dataset and append its episodes in attempt order.

    Parameters
    ----------
    root : pathlib.Path
        The datasets directory.
    dataset_id : str
        ``(namespace/)name-vN``.
    fingerprint : dict
        The collection settings that define the dataset (JSON-ready). A rerun resumes only if
        they are equal; the number of episodes is not part of them.
    metadata : dict
        This package's dataset metadata (JSON-ready), stored under ``"dpl_aug_env"``.
    env : gymnasium.Env
        The env the episodes come from (its spec is stored, for ``recover_environment``).
    observation_space, action_space : gymnasium.spaces.Space
        The dataset's spaces.
    overwrite : bool
        Delete an existing dataset at the path first.
    description, algorithm_name : str, optional
        Minari's fields of the same names.
    """

    def __init__(
        self,
        root: Path,
        dataset_id: str,
        *,
        fingerprint: dict[str, Any],
        metadata: dict[str, Any],
        env: Any,
        observation_space: Any,
        action_space: Any,
        overwrite: bool = False,
        description: str | None = None,
        algorithm_name: str | None = None,
    ) -> None:
        self.root = resolve_root(root)
        self.dataset_id = check_dataset_id(dataset_id)
        self.path = self.root / dataset_id
        self.fingerprint = _jsonable(fingerprint)
        self.digest = fingerprint_digest(self.fingerprint)
        self.metadata = _jsonable(metadata)
        self.env = env
        self.observation_space = observation_space
        self.action_space = action_space
        self.overwrite = overwrite
        self.description = description
        self.algorithm_name = algorithm_name
        self.dataset = None
        self.attempts: list[dict[str, Any]] = []
        self.resumed_episodes = 0

    # ------------------------------------------------------------------ open
    @property
    def kept(self) -> int:
        """Episodes in the dataset."""
        return 0 if self.dataset is None else int(self.dataset.total_episodes)

    @property
    def resolved(self) -> int:
        """Attempts resolved so far (kept or discarded); the next attempt's index."""
        return len(self.attempts)

    def open(self, run: dict[str, Any]) -> None:
        """Create the dataset, or check and repair it for resuming; record this run.

        Raises
        ------
        DatasetError
            The path holds something that is not this collection's dataset (another dataset,
            other settings, other spaces, files that are no dataset) and ``overwrite`` is
            False, or the dataset is corrupt.
        """
        if self.overwrite and self.path.exists():
            self._remove_existing()
        if not self.path.exists():
            self._create()
        self.dataset = self._check_existing()
        self._repair()
        self._load_ledger()
        self.resumed_episodes = self.kept
        ours = package_metadata(self.dataset)
        ours["runs"] = [*ours.get("runs", []), _jsonable(run)]
        self.dataset.storage.update_metadata({METADATA_KEY: ours})

    def _remove_existing(self) -> None:
        path = self.path
        if not path.is_dir():
            raise DatasetError(f"{path} exists and is not a directory; refusing to delete it")
        entries = {p.name for p in path.iterdir()}
        if entries and not ({"data", LEDGER_FILE} & entries):
            raise DatasetError(
                f"{path} is not a dataset (it holds {', '.join(sorted(entries)[:5])}); "
                "refusing to delete it"
            )
        shutil.rmtree(path)

    def _create(self) -> None:
        import minari

        self.root.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=".dpl_aug_create-", dir=self.root))
        try:
            with minari_root(tmp), warnings.catch_warnings():
                for message in _MINARI_NOISE:
                    warnings.filterwarnings("ignore", message=message)
                created = minari.create_dataset_from_buffers(
                    self.dataset_id,
                    [],
                    env=self.env,
                    observation_space=self.observation_space,
                    action_space=self.action_space,
                    algorithm_name=self.algorithm_name,
                    author="dpl_aug_env",
                    description=self.description,
                    requirements=self.metadata.get("requirements"),
                    jpeg_encoding=False,
                )
            created.storage.update_metadata({METADATA_KEY: self._initial_metadata()})
            staged_dir = tmp / self.dataset_id
            _atomic_write_json(staged_dir / LEDGER_FILE, self._ledger_value([]))
            self.path.parent.mkdir(parents=True, exist_ok=True)
            for marker in tmp.rglob("namespace_metadata.json"):
                target = self.root / marker.relative_to(tmp)
                if not target.exists():
                    target.parent.mkdir(parents=True, exist_ok=True)
                    shutil.copyfile(marker, target)
            os.rename(staged_dir, self.path)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)

    def _initial_metadata(self) -> dict[str, Any]:
        return {
            **self.metadata,
            "format": FORMAT_VERSION,
            "collection": self.fingerprint,
            "fingerprint": self.digest,
            "runs": [],
        }

    def _same_but_for_paths(self, ours: Mapping[str, Any]) -> bool:
        """Whether the dataset's settings equal ours but for a checkpoint's directory."""
        from dpl_aug_env.data.config import portable_fingerprint

        theirs = ours.get("collection")
        if not isinstance(theirs, Mapping) or not isinstance(ours.get("fingerprint"), str):
            return False
        if fingerprint_digest(theirs) != ours["fingerprint"]:
            return False
        return portable_fingerprint(theirs) == portable_fingerprint(self.fingerprint)

    def _check_existing(self):
        from minari.serialization import serialize_space

        path = self.path
        if not (path / "data").is_dir():
            raise DatasetError(
                f"{path} exists and is not a dataset; pass overwrite=True (--overwrite) to "
                "replace it, or choose another dataset id or root"
            )
        dataset = open_dataset(self.dataset_id, self.root)
        ours = dataset.storage.metadata.get(METADATA_KEY)
        if not isinstance(ours, dict) or "collection" not in ours:
            raise DatasetError(
                f"{path} holds another dataset (not written by dpl_aug_env.data); pass "
                "overwrite=True (--overwrite) to replace it, or choose another dataset id"
            )
        if ours.get("fingerprint") != self.digest and self._same_but_for_paths(ours):
            self.digest = ours["fingerprint"]  # its staged records and ledger carry this one
            self.fingerprint = ours["collection"]
        if ours.get("fingerprint") != self.digest:
            theirs = ours.get("collection", {})
            keys = sorted(set(theirs) | set(self.fingerprint))
            diff = [
                f"{k}: {theirs.get(k)!r} there, {self.fingerprint.get(k)!r} now"
                for k in keys
                if theirs.get(k) != self.fingerprint.get(k)
            ]
            raise DatasetError(
                f"{path} holds a dataset collected with other settings ("
                + ("; ".join(diff) if diff else "another format")
                + "); pass overwrite=True (--overwrite) to replace it, or choose another "
                "dataset id"
            )
        for name, have, want in (
            ("observation", dataset.observation_space, self.observation_space),
            ("action", dataset.action_space, self.action_space),
        ):
            if serialize_space(have) != serialize_space(want):
                raise DatasetError(
                    f"the {name} space of dataset {self.dataset_id!r} ({have}) does not match "
                    f"the env's ({want}); pass overwrite=True (--overwrite) to replace it"
                )
        return dataset

    def _repair(self) -> None:
        """Remove episode groups a crash left half written (see the module notes)."""
        import h5py

        storage = self.dataset.storage
        total = int(storage.metadata["total_episodes"])
        main = storage.data_path / "main_data.hdf5"
        with h5py.File(main, "a") as file:
            ids = sorted(
                int(name.split("_", 1)[1]) for name in file.keys() if name.startswith("episode_")
            )
            complete = 0
            for i in ids:
                if i == complete and i < total and "attempt" in file[f"episode_{i}"].attrs:
                    complete += 1
                else:
                    break
            if any(
                "attempt" in file[f"episode_{i}"].attrs and i < total for i in ids if i >= complete
            ):
                raise DatasetError(
                    f"dataset {self.dataset_id!r} at {self.path} is corrupt: episode "
                    f"{complete} is incomplete but later episodes are not; pass "
                    "overwrite=True (--overwrite) to start again"
                )
            dropped = [i for i in ids if i >= complete]
            for i in dropped:
                del file[f"episode_{i}"]
            steps = sum(int(file[f"episode_{i}"].attrs["total_steps"]) for i in range(complete))
        if dropped or total != complete:
            storage.update_metadata({"total_episodes": complete, "total_steps": steps})
            self.dataset = open_dataset(self.dataset_id, self.root)

    def _ledger_value(self, attempts: list[dict[str, Any]]) -> dict[str, Any]:
        return {"format": FORMAT_VERSION, "fingerprint": self.digest, "attempts": attempts}

    def _load_ledger(self) -> None:
        """Read the ledger and reconcile it with the episodes in the dataset."""
        ledger_file = self.path / LEDGER_FILE
        attempts: list[dict[str, Any]] = []
        if ledger_file.exists():
            ledger = _read_json(ledger_file, "collection ledger")
            if ledger.get("fingerprint") == self.digest:
                attempts = list(ledger.get("attempts", []))
        kept = {int(m["attempt"]): (i, m) for i, m in enumerate(episode_metadata(self.dataset))}
        # The ledger is trusted up to its first entry that disagrees with the dataset.
        good: list[dict[str, Any]] = []
        for position, entry in enumerate(attempts):
            attempt = entry.get("attempt")
            in_dataset = attempt in kept
            if attempt != position or bool(entry.get("kept")) != in_dataset:
                break
            if in_dataset and entry.get("episode_id") != kept[attempt][0]:
                break
            good.append(entry)
        # Episodes whose ledger entry a crash prevented: the dataset is the authority.
        for attempt in sorted(kept):
            if attempt < len(good):
                continue
            while len(good) < attempt:  # attempts before it were resolved and discarded
                good.append({"attempt": len(good), "kept": False, "success": None})
            episode_id, meta = kept[attempt]
            good.append(
                {
                    "attempt": attempt,
                    "seed": meta.get("seed"),
                    "success": meta.get("success"),
                    "kept": True,
                    "episode_id": episode_id,
                    "dataset_steps": meta.get("dataset_steps"),
                }
            )
        self.attempts = good
        _atomic_write_json(ledger_file, self._ledger_value(self.attempts))

    # ------------------------------------------------------------------ staging
    def _staged_path(self, attempt: int) -> Path:
        return self.path / STAGING_DIR / f"attempt_{attempt:06d}.npz"

    def stage(self, record: EpisodeRecord) -> None:
        """Keep a finished episode on disk until the attempts before it are resolved."""
        record.save(self._staged_path(record.attempt), self.digest)

    def staged_records(self) -> dict[int, EpisodeRecord]:
        """Staged episodes of unresolved attempts (stale or foreign files are deleted)."""
        out: dict[int, EpisodeRecord] = {}
        folder = self.path / STAGING_DIR
        if not folder.is_dir():
            return out
        for file in sorted(folder.iterdir()):
            keep = False
            if file.suffix == ".npz" and not file.name.startswith("."):
                try:
                    record, digest = EpisodeRecord.load(file)
                    keep = digest == self.digest and record.attempt >= self.resolved
                except (OSError, ValueError, KeyError) as error:
                    warnings.warn(
                        f"ignoring unreadable staged episode {file}: {error}", stacklevel=2
                    )
                if keep:
                    out[record.attempt] = record
            if not keep:
                file.unlink(missing_ok=True)
        return out

    # ------------------------------------------------------------------ append
    def resolve(self, record: EpisodeRecord, keep: bool) -> dict[str, Any]:
        """Append the next attempt's episode (if ``keep``) and record the attempt.

        Returns
        -------
        dict
            The attempt's ledger entry.

        Raises
        ------
        ValueError
            If ``record`` is not the next attempt.
        """
        if record.attempt != self.resolved:
            raise ValueError(f"attempt {record.attempt} resolved out of order ({self.resolved})")
        entry = {**record.summary(), "kept": bool(keep)}
        with deferred_signals():
            if keep:
                episode_id = self.kept
                attrs = flatten_attrs({k: v for k, v in record.metadata.items() if k != "seed"})
                self.dataset.update_dataset_from_buffer([record.to_buffer()])
                self.dataset.storage.update_episode_metadata([attrs], [episode_id])
                entry["episode_id"] = episode_id
            self.attempts.append(entry)
            _atomic_write_json(self.path / LEDGER_FILE, self._ledger_value(self.attempts))
        self._staged_path(record.attempt).unlink(missing_ok=True)
        return entry

    def finish(self, summary: dict[str, Any]) -> None:
        """Store the collection's summary in the dataset metadata and clear the staging area."""
        ours = package_metadata(self.dataset)
        ours["summary"] = _jsonable(summary)
        self.dataset.storage.update_metadata({METADATA_KEY: ours})
        staging = self.path / STAGING_DIR
        if staging.is_dir() and not any(staging.iterdir()):
            staging.rmdir()
