"""The room's appearance per reset: the floor, the washer's housing, the light, the camera's pose.

``GarmentPickPlace-v1`` varies what the task is made of (the garment, the basket, the drum, the
light's strength) but shows every episode in the same room. An :class:`Appearance` is a
distribution over what the room looks like; the env draws from it per reset when it is made
with ``appearance="train"`` or ``appearance="heldout"`` (:data:`APPEARANCES`). The two sets are
disjoint: other floor patterns, other hues, a light outside the training range and tilted
further. Neither changes the physics or the task a seed draws: with the same seed and actions,
every state is the same in all three rooms, only the pixels differ.

The default (``appearance=None`` or ``"default"``) draws nothing, and v1's episodes stay as
they are (``tests/test_env_v1_frozen.py``).
"""

from __future__ import annotations

import colorsys
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import ndimage

Band = tuple[float, float]

FLOOR_PATTERNS = ("checker", "stripes", "plain", "tiles", "dots", "noise")
"""Patterns the floor's texture can be drawn with."""

APPEARANCE_STREAM = 0xA99E
"""Mixed into the reset seed to seed the appearance's own generator, so that drawing an
appearance leaves the task's draws (``env.np_random``) untouched."""


def _check_bands(name: str, bands: tuple[Band, ...], low: float, high: float) -> None:
    if not bands or any(
        len(b) != 2 or not (low <= b[0] <= b[1] <= high) or not all(map(math.isfinite, b))
        for b in bands
    ):
        raise ValueError(f"{name} must be (low, high) pairs within [{low}, {high}], got {bands}")


def _draw_in(rng: np.random.Generator, bands: tuple[Band, ...]) -> float:
    """Draw uniformly over the union of ``bands`` (weighted by their widths)."""
    widths = np.array([b[1] - b[0] for b in bands])
    k = int(rng.choice(len(bands), p=widths / widths.sum())) if widths.sum() > 0 else 0
    return float(rng.uniform(*bands[k]))


def bands_overlap(a: tuple[Band, ...], b: tuple[Band, ...]) -> bool:
    """Whether any band of ``a`` shares more than a point with any band of ``b``."""
    return any(min(x[1], y[1]) > max(x[0], y[0]) for x in a for y in b)


@dataclass(frozen=True)
class Appearance:
    """A distribution of room appearances, drawn once per reset.

    Attributes
    ----------
    name : str
        What results and ``info["appearance"]`` call it.
    floor_patterns : tuple of str
        Patterns of the floor's texture (a subset of :data:`FLOOR_PATTERNS`), one drawn per reset.
    hues : tuple of (float, float)
        Bands of HSV hue in [0, 1] that the floor's two colours, the housing's colour and the
        light's tint are drawn from.
    floor_saturation, floor_value : (float, float)
        HSV saturation and value of the floor's colours, in [0, 1].
    housing_saturation, housing_value : (float, float)
        HSV saturation and value of the washer housing's colour (the door ring is 0.6 times
        as bright), in [0, 1].
    light_factor : tuple of (float, float)
        Bands of the factor on every light's diffuse and ambient colour, applied on top of
        v1's own ``light_scale`` draw.
    light_tint : (float, float)
        Saturation of the light's tint, in [0, 1] (0: white light).
    light_tilt : tuple of (float, float)
        Bands of the ceiling light's tilt from straight down [rad], in a drawn direction.
    camera_shift : float
        Largest offset of the head camera's position along each axis of the head's frame [m].
    camera_aim_shift : float
        Largest offset of the point it looks at along each world axis [m].
    """

    name: str
    floor_patterns: tuple[str, ...]
    hues: tuple[Band, ...]
    floor_saturation: Band
    floor_value: Band
    housing_saturation: Band
    housing_value: Band
    light_factor: tuple[Band, ...]
    light_tint: Band
    light_tilt: tuple[Band, ...]
    camera_shift: float = 0.01
    camera_aim_shift: float = 0.02

    def __post_init__(self) -> None:
        unknown = set(self.floor_patterns) - set(FLOOR_PATTERNS)
        if not self.floor_patterns or unknown:
            raise ValueError(
                f"floor_patterns must be some of {FLOOR_PATTERNS}, got {self.floor_patterns}"
            )
        _check_bands("hues", self.hues, 0.0, 1.0)
        for name in ("floor_saturation", "floor_value", "housing_saturation", "housing_value",
                     "light_tint"):  # fmt: skip
            _check_bands(name, (getattr(self, name),), 0.0, 1.0)
        _check_bands("light_factor", self.light_factor, 0.0, 4.0)
        _check_bands("light_tilt", self.light_tilt, 0.0, math.pi / 2)
        for name in ("camera_shift", "camera_aim_shift"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and 0 <= value <= 0.1):
                raise ValueError(f"{name} must be in [0, 0.1] m, got {value!r}")

    def draw(self, rng: np.random.Generator) -> dict[str, Any]:
        """Draw one room; every value is JSON-ready (colours RGB in [0, 1], angles in rad)."""

        def colour(saturation: Band, value: Band) -> list[float]:
            rgb = colorsys.hsv_to_rgb(
                _draw_in(rng, self.hues), rng.uniform(*saturation), rng.uniform(*value)
            )
            return [float(c) for c in rgb]

        tint_rgb = colorsys.hsv_to_rgb(_draw_in(rng, self.hues), rng.uniform(*self.light_tint), 1)
        return {
            "name": self.name,
            "floor_pattern": str(rng.choice(list(self.floor_patterns))),
            "floor_colours": [colour(self.floor_saturation, self.floor_value) for _ in range(2)],
            "floor_scale": int(rng.integers(2, 7)),
            "floor_seed": int(rng.integers(2**31)),
            "housing_colour": colour(self.housing_saturation, self.housing_value),
            "light_factor": _draw_in(rng, self.light_factor),
            "light_tint": [float(c) for c in tint_rgb],
            "light_tilt_rad": _draw_in(rng, self.light_tilt),
            "light_azimuth_rad": float(rng.uniform(-math.pi, math.pi)),
            "camera_shift_m": rng.uniform(-self.camera_shift, self.camera_shift, 3).tolist(),
            "camera_aim_shift_m": rng.uniform(
                -self.camera_aim_shift, self.camera_aim_shift, 3
            ).tolist(),
        }


TRAIN = Appearance(
    name="train",
    floor_patterns=("checker", "stripes", "plain"),
    hues=((0.00, 0.10), (0.25, 0.40), (0.55, 0.68)),
    floor_saturation=(0.10, 0.50),
    floor_value=(0.35, 0.85),
    housing_saturation=(0.05, 0.40),
    housing_value=(0.65, 0.95),
    light_factor=((0.80, 1.25),),
    light_tint=(0.0, 0.20),
    light_tilt=((0.0, 0.35),),
)
"""The rooms of training demonstrations."""

HELDOUT = Appearance(
    name="heldout",
    floor_patterns=("tiles", "dots", "noise"),
    hues=((0.13, 0.22), (0.43, 0.52), (0.72, 0.95)),
    floor_saturation=(0.10, 0.50),
    floor_value=(0.35, 0.85),
    housing_saturation=(0.05, 0.40),
    housing_value=(0.65, 0.95),
    light_factor=((0.50, 0.70), (1.35, 1.60)),
    light_tint=(0.0, 0.20),
    light_tilt=((0.45, 0.70),),
)
"""Rooms never used in training: the other patterns, hues, light factors and tilts."""

APPEARANCES: dict[str, Appearance | None] = {"default": None, "train": TRAIN, "heldout": HELDOUT}
"""The named appearances of ``gym.make(..., appearance=NAME)``; ``default`` is v1's one room."""


def resolve(appearance: str | Appearance | None) -> Appearance | None:
    """Return the :class:`Appearance` a name stands for (``None`` for v1's default room).

    Raises
    ------
    ValueError
        An unknown name or a value of another type.
    """
    if appearance is None or isinstance(appearance, Appearance):
        return appearance
    if isinstance(appearance, str) and appearance in APPEARANCES:
        return APPEARANCES[appearance]
    raise ValueError(
        f"unknown appearance {appearance!r}; choose one of {sorted(APPEARANCES)} "
        "or pass an Appearance"
    )


# ----------------------------------------------------------------------------- floor textures
def _checker(u: np.ndarray, v: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    return ((np.floor(u * n) + np.floor(v * n)) % 2).astype(float)


def _stripes(u: np.ndarray, v: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    along = u if rng.random() < 0.5 else v
    return (np.floor(along * 2 * n) % 2).astype(float)


def _plain(u: np.ndarray, v: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    return np.zeros_like(u)


def _tiles(u: np.ndarray, v: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    grout = 0.06
    fu, fv = (u * n) % 1.0, (v * n) % 1.0
    return ((fu < grout) | (fv < grout)).astype(float)


def _dots(u: np.ndarray, v: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    fu, fv = (u * 2 * n) % 1.0 - 0.5, (v * 2 * n) % 1.0 - 0.5
    return (fu**2 + fv**2 < 0.3**2).astype(float)


def _noise(u: np.ndarray, v: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    cells = rng.random((2 * n, 2 * n))
    field = ndimage.zoom(np.tile(cells, (2, 2)), u.shape[0] / (2 * n), order=3, mode="wrap")
    field = field[: u.shape[0], : u.shape[1]]
    return np.clip((field - field.min()) / max(np.ptp(field), 1e-9), 0.0, 1.0)


PATTERN_MASKS: dict[str, Callable[..., np.ndarray]] = {
    "checker": _checker,
    "stripes": _stripes,
    "plain": _plain,
    "tiles": _tiles,
    "dots": _dots,
    "noise": _noise,
}
"""Each pattern as a mask in [0, 1] over the texture (0: the first colour, 1: the second)."""


def floor_texture(drawn: dict[str, Any], height: int, width: int) -> np.ndarray:
    """Return the floor's texture of a drawn room, uint8 of shape ``(height, width, 3)``."""
    rng = np.random.default_rng(drawn["floor_seed"])
    v, u = np.mgrid[0:height, 0:width] / np.array([height, width]).reshape(2, 1, 1)
    mask = PATTERN_MASKS[drawn["floor_pattern"]](u, v, drawn["floor_scale"], rng)
    first, second = (np.asarray(c, dtype=float) for c in drawn["floor_colours"])
    rgb = first + mask[..., None] * (second - first)
    return np.round(255 * np.clip(rgb, 0.0, 1.0)).astype(np.uint8)


def tilted(direction: np.ndarray, tilt: float, azimuth: float) -> np.ndarray:
    """Tilt a downward light ``direction`` by ``tilt`` [rad] towards ``azimuth`` [rad]."""
    out = np.array(
        [math.sin(tilt) * math.cos(azimuth), math.sin(tilt) * math.sin(azimuth), -math.cos(tilt)]
    )
    return out * float(np.linalg.norm(direction))


__all__ = [
    "APPEARANCES",
    "APPEARANCE_STREAM",
    "FLOOR_PATTERNS",
    "HELDOUT",
    "TRAIN",
    "Appearance",
    "bands_overlap",
    "floor_texture",
    "resolve",
    "tilted",
]
