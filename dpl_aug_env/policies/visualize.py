"""Pictures of SARNN: attention points drawn on camera frames, and training loss curves.

Drawing is plain numpy (no OpenCV); the loss plot and PNG strips use matplotlib, imported only
when called (the ``plots`` extra).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

POINT_COLORS = np.array(
    [
        [230, 25, 75],
        [60, 180, 75],
        [255, 225, 25],
        [0, 130, 200],
        [245, 130, 48],
        [145, 30, 180],
        [70, 240, 240],
        [240, 50, 230],
    ],
    dtype=np.uint8,
)
"""One colour per attention point (cycled when k > 8)."""


def upscale(image: np.ndarray, factor: int) -> np.ndarray:
    """Nearest-neighbour upscaling of an (H, W, 3) image by an integer ``factor``."""
    if factor < 1:
        raise ValueError(f"factor must be >= 1, got {factor}")
    return np.repeat(np.repeat(np.asarray(image), factor, axis=0), factor, axis=1)


def draw_points(
    image: np.ndarray,
    points: np.ndarray,
    *,
    style: str = "cross",
    radius: int | None = None,
    model_image_size: tuple[int, int] | None = None,
    feature_size: tuple[int, int] | None = None,
) -> np.ndarray:
    """Return a copy of ``image`` with attention points drawn on it.

    Parameters
    ----------
    image : numpy.ndarray
        (H, W, 3) uint8: the model's input frame, or that frame upscaled.
    points : numpy.ndarray
        (k, 2) points (x, y) in [0, 1] as the spatial softmax gives them.
    style : {"cross", "circle"}
        Markers: crosses (e.g. points extracted from the frame) or rings (points predicted).
    radius : int, optional
        Marker size [px]; default ``max(2, H // 20)``.
    model_image_size, feature_size : tuple of int, optional
        (H, W) of the model's input and (H', W') of its feature maps (e.g. 64 x 64 and
        58 x 58): a point then lands on the image pixel its feature-map cell is centred on
        (the valid convolutions trim ``(H - H') / 2`` pixels each side). Default: the points
        span the whole image.

    Returns
    -------
    numpy.ndarray
        (H, W, 3) uint8.
    """
    out = np.array(image, dtype=np.uint8, copy=True)
    height, width = out.shape[:2]
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    radius = radius or max(2, height // 20)
    if style not in ("cross", "circle"):
        raise ValueError(f"style must be 'cross' or 'circle', got {style!r}")
    yy, xx = np.mgrid[0:height, 0:width]
    for i, (x, y) in enumerate(pts):
        if feature_size is not None and model_image_size is not None:
            (mh, mw), (fh, fw) = model_image_size, feature_size
            row = (mh - fh) / 2 + y * (fh - 1)
            col = (mw - fw) / 2 + x * (fw - 1)
            cy = (row + 0.5) * height / mh - 0.5
            cx = (col + 0.5) * width / mw - 0.5
        else:
            cy, cx = y * (height - 1), x * (width - 1)
        color = POINT_COLORS[i % len(POINT_COLORS)]
        if style == "cross":
            mask = ((np.abs(yy - cy) < 0.75) & (np.abs(xx - cx) <= radius)) | (
                (np.abs(xx - cx) < 0.75) & (np.abs(yy - cy) <= radius)
            )
        else:
            mask = np.abs(np.hypot(yy - cy, xx - cx) - radius) < 0.75
        out[mask] = color
    return out


def attention_frame(
    image: np.ndarray,
    enc_points: np.ndarray | None,
    dec_points: np.ndarray | None = None,
    *,
    scale: int = 4,
    feature_size: tuple[int, int] | None = None,
) -> np.ndarray:
    """Upscale a camera frame and draw extracted points (crosses) and predicted ones (rings).

    Parameters
    ----------
    image : numpy.ndarray
        (H, W, 3) uint8 model input.
    enc_points, dec_points : numpy.ndarray, optional
        (k, 2) points in [0, 1] (e.g. :attr:`SARNNPolicy.last_enc_points` and
        :attr:`SARNNPolicy.last_dec_points`).
    scale : int
        Integer upscaling factor.
    feature_size : tuple of int, optional
        The model's feature-map size (``SARNNConfig.feature_size``), for exact placement.

    Returns
    -------
    numpy.ndarray
        (scale H, scale W, 3) uint8.
    """
    big = upscale(image, scale)
    size = tuple(np.asarray(image).shape[:2])
    kwargs = {"model_image_size": size, "feature_size": feature_size}
    if enc_points is not None:
        big = draw_points(big, enc_points, style="cross", **kwargs)
    if dec_points is not None:
        big = draw_points(big, dec_points, style="circle", **kwargs)
    return big


def save_png(path: str | Path, image: np.ndarray) -> Path:
    """Write an (H, W, 3) uint8 image as PNG (matplotlib); parent folders are created."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    plt.imsave(path, np.asarray(image, dtype=np.uint8))
    return path


def frame_strip(frames: Sequence[np.ndarray], columns: int = 8) -> np.ndarray:
    """Tile equal-size (H, W, 3) frames into a grid, ``columns`` per row (black padding)."""
    if not frames:
        raise ValueError("no frames")
    h, w = frames[0].shape[:2]
    rows = -(-len(frames) // columns)
    canvas = np.zeros((rows * h, min(columns, len(frames)) * w, 3), dtype=np.uint8)
    for i, frame in enumerate(frames):
        r, c = divmod(i, columns)
        canvas[r * h : (r + 1) * h, c * w : (c + 1) * w] = frame
    return canvas


def write_frames(path: str | Path, frames: Sequence[np.ndarray], fps: int = 10) -> Path:
    """Write frames as an mp4 (imageio + ffmpeg) or, for ``.png``, a contact sheet of every 5th.

    Parameters
    ----------
    path : str or pathlib.Path
        ``.mp4`` or ``.png``; parent folders are created.
    frames : sequence of numpy.ndarray
        Equal-size (H, W, 3) uint8 frames.
    fps : int
        Frame rate of the video (10: the policy rate, real time).
    """
    path = Path(path)
    if not frames:
        raise ValueError("no frames to write")
    if path.suffix.lower() == ".png":
        return save_png(path, frame_strip(list(frames)[::5], columns=8))
    if path.suffix.lower() != ".mp4":
        raise ValueError(f"write .mp4 or .png, got {path.name!r}")
    import imageio.v2 as imageio

    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.stem + ".tmp" + path.suffix)
    imageio.mimsave(tmp, list(frames), fps=fps, macro_block_size=1)
    tmp.replace(path)
    return path


def plot_losses(history: dict[str, list[float]], path: str | Path) -> Path:
    """Write the training curves (log scale) of :func:`~dpl_aug_env.policies.train_sarnn`.

    Left: the total training loss and the held-out selection loss; right: the unweighted image,
    joint and point MSEs, training (solid) and held-out (dashed).
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    epochs = np.asarray(history["epoch"])
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), constrained_layout=True)
    axes[0].plot(epochs, history["train_loss"], label="train (weighted)")
    val = np.asarray(history["val_loss"], dtype=float)
    if np.isfinite(val).any():
        ok = np.isfinite(val)
        axes[0].plot(epochs[ok], val[ok], label="held-out (selection)")
    axes[0].set_title("loss")
    for key, color in (("image", "C0"), ("joint", "C1"), ("point", "C2")):
        axes[1].plot(epochs, history[f"train_{key}"], color=color, label=f"{key} train")
        v = np.asarray(history[f"val_{key}"], dtype=float)
        ok = np.isfinite(v)
        if ok.any():
            axes[1].plot(epochs[ok], v[ok], "--", color=color, label=f"{key} held-out")
    axes[1].set_title("MSE per term (unweighted)")
    for ax in axes:
        ax.set_xlabel("epoch")
        ax.set_yscale("log")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
