"""Attention targets from the demonstrations' recorded states: where SARNN's points should be.

SARNN sees the image only through its k attention points. To put them on chosen things, its
position encoder is first trained onto targets projected from the simulator's state
(:mod:`dpl_aug_env.policies.attention_encoder`). The demonstrations store frames and joints,
not the garment's state, so each one is rerun: the demonstrator is run again on the episode's
seed (its rerun joints are checked against the recorded ones, bit for bit) and the garment's
vertices and the pinch point are kept per frame (:func:`collect_states`, cached per episode
under :func:`state_path`). :func:`load_frames` then gives every frame with its targets in the
64 x 64 head-camera image:

==========  =================================================================
point       target
==========  =================================================================
0           the garment's centroid
1           the gripper's pinch point
2           the basket floor's centre
3, 4        two opposite corners of the garment (vertices 0 and 80 of the 9 x 9 cloth)
==========  =================================================================
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from dpl_aug_env.policies.attention import project_to_image

TARGET_NAMES = ("garment", "pinch", "basket", "corner_0", "corner_80")
"""The encoder's targets, in the order of its points."""
IMAGE_SIZE = (64, 64)
"""(height, width) [px] of the head-camera image the targets are projected into."""


def garment_and_pinch(base: Any) -> tuple[np.ndarray, np.ndarray]:
    """Return the garment's vertices (n, 3) and the pinch point (3,) [m, world frame].

    Parameters
    ----------
    base : GarmentPickPlaceEnv
        The unwrapped env.
    """
    return base.garment_vertices().copy(), base.data.site_xpos[base._pinch_site].copy()


def replay_states(env_id: str, seed: int, steps: int, joints: np.ndarray) -> dict[str, np.ndarray]:
    """Rerun one demonstration; return its per-frame garment vertices and pinch point.

    The demonstrator is rerun on its seed rather than its recorded actions: the dataset's
    actions are the servo's setpoints, which differ from the commands where the env's limits
    bind, and their replay drifts from the recording.

    Parameters
    ----------
    env_id : str
        The env the demonstration was recorded on.
    seed : int
        Its reset seed.
    steps : int
        Its steps (frames - 1).
    joints : numpy.ndarray
        (steps + 1, J) recorded joints [rad, m], checked against the rerun's.

    Returns
    -------
    dict
        ``vertices`` (steps + 1, n, 3) and ``pinch`` (steps + 1, 3), float32 [m, world].

    Raises
    ------
    RuntimeError
        The rerun's joints differ from the recorded ones (another demonstrator or env).
    """
    import gymnasium as gym

    from dpl_aug_env.policies.factory import make_demonstrator

    env = gym.make(env_id, obs_mode="state")
    try:
        obs, _ = env.reset(seed=seed)
        demonstrator = make_demonstrator(env)
        demonstrator.reset(seed=seed)
        base = env.unwrapped
        vertices, pinches = [], []

        def keep(obs: dict, frame: int) -> None:
            if not np.array_equal(obs["agent_pos"], joints[frame]):
                raise RuntimeError(
                    f"seed {seed}: rerun joints differ from the recorded ones at frame {frame}"
                )
            v, p = garment_and_pinch(base)
            vertices.append(v.astype(np.float32))
            pinches.append(p.astype(np.float32))

        keep(obs, 0)
        for t in range(steps):
            obs, *_ = env.step(demonstrator.act(obs))
            keep(obs, t + 1)
    finally:
        env.close()
    return {"vertices": np.array(vertices), "pinch": np.array(pinches)}


def state_path(cache: str | Path, sequence: Any) -> Path:
    """Where one demonstration's rerun states are cached (one ``.npz`` per episode).

    Parameters
    ----------
    cache : str or pathlib.Path
        The states directory.
    sequence : EpisodeSequence
        The demonstration (its ``dataset_id`` and ``episode_id``).
    """
    name = sequence.dataset_id.replace("/", "__")
    return Path(cache) / name / f"episode_{sequence.episode_id}.npz"


def _replay_job(job: tuple[str, int, int, np.ndarray, str]) -> str:
    env_id, seed, steps, joints, path = job
    states = replay_states(env_id, seed, steps, joints)
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(path).with_suffix(".tmp.npz")
    np.savez_compressed(tmp, **states)
    tmp.replace(path)
    return path


def collect_states(
    sequences: Sequence[Any],
    env_id: str,
    cache: str | Path,
    workers: int = 2,
    log: Callable[[str], None] = print,
) -> int:
    """Cache each demonstration's rerun states at :func:`state_path`; skip those cached.

    Parameters
    ----------
    sequences : sequence of EpisodeSequence
        The demonstrations (``seed``, ``joints``, ``dataset_id``, ``episode_id``).
    env_id : str
        The env they were recorded on.
    cache : str or pathlib.Path
        The states directory.
    workers : int
        Processes (spawned); 1 reruns in this process.
    log : callable
        Progress lines.

    Returns
    -------
    int
        The demonstrations rerun (not cached before).
    """
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be an int >= 1, got {workers!r}")
    jobs = [
        (env_id, int(s.seed), len(s.joints) - 1, s.joints, str(path))
        for s in sequences
        if not (path := state_path(cache, s)).exists()
    ]
    log(f"states: {len(sequences) - len(jobs)} cached, {len(jobs)} to replay")
    start = time.perf_counter()
    if workers == 1 or len(jobs) <= 1:
        done = map(_replay_job, jobs)
        for n, path in enumerate(done, 1):
            log(f"  {n}/{len(jobs)} {Path(path).name} {time.perf_counter() - start:.0f} s")
        return len(jobs)
    from multiprocessing import get_context

    with get_context("spawn").Pool(workers) as pool:
        for n, path in enumerate(pool.imap_unordered(_replay_job, jobs), 1):
            log(f"  {n}/{len(jobs)} {Path(path).name} {time.perf_counter() - start:.0f} s")
    return len(jobs)


def episode_targets(base: Any, states: Any) -> np.ndarray:
    """Return one episode's targets (T, 5, 2) [px] (column, row) in the 64 x 64 image.

    Parameters
    ----------
    base : GarmentPickPlaceEnv
        After the episode's reset (the basket and the camera are where they are then).
    states : mapping
        The episode's rerun states (:func:`replay_states`).
    """
    vertices, pinch = states["vertices"].astype(float), states["pinch"].astype(float)
    frames = len(vertices)
    world = np.stack(
        [
            vertices.mean(axis=1),
            pinch,
            np.broadcast_to(base.basket_centre, (frames, 3)),
            vertices[:, 0],
            vertices[:, 80],
        ],
        axis=1,
    )
    pixels = project_to_image(
        base.model, base.data, "head_camera", world.reshape(-1, 3), IMAGE_SIZE
    )
    return pixels.reshape(frames, len(TARGET_NAMES), 2)


def to_feature_coordinates(pixels: np.ndarray, feature_size: tuple[int, int]) -> np.ndarray:
    """Invert :func:`~dpl_aug_env.policies.attention.attention_pixels`: pixels to points.

    Parameters
    ----------
    pixels : numpy.ndarray
        (..., 2) [px] (column, row) in the 64 x 64 image.
    feature_size : tuple of int
        (height, width) of the encoder's feature map.

    Returns
    -------
    numpy.ndarray
        (..., 2) points in [0, 1] of the feature map, NaN where the target lies outside it.
    """
    fh, fw = feature_size
    x = (pixels[..., 0] - 0.5 - (IMAGE_SIZE[1] - fw) / 2) / (fw - 1)
    y = (pixels[..., 1] - 0.5 - (IMAGE_SIZE[0] - fh) / 2) / (fh - 1)
    points = np.stack([x, y], axis=-1)
    outside = ~np.all((points >= 0) & (points <= 1), axis=-1)
    points[outside] = np.nan
    return points


def load_frames(
    sequences: Sequence[Any],
    env_id: str,
    cache: str | Path,
    appearances: Mapping[str, Any] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Return all frames (N, 64, 64, 3) uint8 of the sequences and their targets (N, 5, 2) [px].

    Parameters
    ----------
    sequences : sequence of EpisodeSequence
    env_id : str
        The env they were recorded on.
    cache : str or pathlib.Path
        Their rerun states (:func:`collect_states`).
    appearances : mapping, optional
        Dataset id to the ``appearance`` its demonstrations were recorded with (absent or
        None: the default room). The room matters here because it jitters the head camera,
        which moves every target in the image.

    Raises
    ------
    FileNotFoundError
        A sequence's states are not cached (run :func:`collect_states` first).
    RuntimeError
        Cached states whose frame count differs from their episode's.
    """
    import gymnasium as gym

    appearances = dict(appearances or {})
    envs: dict[Any, Any] = {}  # one env per room (a name, an Appearance or None)
    images, targets = [], []
    try:
        for seq in sequences:
            appearance = appearances.get(seq.dataset_id)
            if appearance not in envs:
                room = {} if appearance is None else {"appearance": appearance}
                envs[appearance] = gym.make(env_id, obs_mode="state", **room)
            env = envs[appearance]
            env.reset(seed=int(seq.seed))
            path = state_path(cache, seq)
            if not path.is_file():
                raise FileNotFoundError(f"no rerun states at {path}: collect the states first")
            states = np.load(path)
            if len(states["vertices"]) != len(seq.images):
                raise RuntimeError(f"{path} does not match its episode")
            images.append(seq.images)
            targets.append(episode_targets(env.unwrapped, states))
    finally:
        for env in envs.values():
            env.close()
    if not images:
        return np.zeros((0, *IMAGE_SIZE, 3), np.uint8), np.zeros((0, len(TARGET_NAMES), 2))
    return np.concatenate(images), np.concatenate(targets)
