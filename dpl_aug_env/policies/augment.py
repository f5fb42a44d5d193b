"""Input augmentation for SARNN training: colour jitter, erasing, noise, shift (torch only).

The reference implementation's image augmentation (``ogata-lab/eipl``,
``eipl/data/dataset.py``, ``MultimodalDataset``), without
torchvision: random erasing (p = 0.5, area 2-33 %, aspect 0.3-3.3, value 0), brightness
0.6-1.4, contrast 0.6-1.4, hue shift 0-0.04 turns, saturation 0.6-1.4, then Gaussian pixel
noise. One set of jitter and erasing parameters is drawn per sequence and shared by all its
frames (the reference applies one transform call to a whole sequence); the noise is per pixel.
The targets of the losses stay clean: only the inputs are augmented.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # torch is imported where it is used, so the settings load without it
    import torch

_GRAY = (0.299, 0.587, 0.114)


@dataclass(frozen=True)
class ImageAugmentation:
    """Parameters of :func:`augment_images`; the defaults are the reference's.

    Attributes
    ----------
    erase_p : float
        Probability of erasing one rectangle (set to 0).
    erase_scale : tuple of float
        Range of the erased area as a fraction of the image.
    erase_ratio : tuple of float
        Range of the erased rectangle's aspect ratio (sampled log-uniformly).
    brightness, contrast, saturation : tuple of float
        Ranges of the multiplicative factors.
    hue : tuple of float
        Range of the hue shift [turns].
    noise_std : float
        Standard deviation of the additive Gaussian pixel noise (images in [0, 1]).
    shift : int
        Largest random shift of the frames [px]: the sequence is padded by ``shift`` pixels
        (edges repeated) and cropped back at one random offset per sequence, the random shift
        of DrQ (Kostrikov et al., 2020; Yarats et al., 2021). 0 (the reference's): none.
    """

    erase_p: float = 0.5
    erase_scale: tuple[float, float] = (0.02, 0.33)
    erase_ratio: tuple[float, float] = (0.3, 3.3)
    brightness: tuple[float, float] = (0.6, 1.4)
    contrast: tuple[float, float] = (0.6, 1.4)
    hue: tuple[float, float] = (0.0, 0.04)
    saturation: tuple[float, float] = (0.6, 1.4)
    noise_std: float = 0.02
    shift: int = 0

    def __post_init__(self) -> None:
        if not (isinstance(self.shift, int) and 0 <= self.shift <= 16):
            raise ValueError(f"shift must be an integer in [0, 16] px, got {self.shift!r}")
        if not (isinstance(self.noise_std, int | float) and self.noise_std >= 0):
            raise ValueError(f"noise_std must be >= 0, got {self.noise_std!r}")
        if not 0 <= self.erase_p <= 1:
            raise ValueError(f"erase_p must be in [0, 1], got {self.erase_p!r}")


def _uniform(low: float, high: float, generator: torch.Generator) -> float:
    import torch

    return low + (high - low) * float(torch.rand((), generator=generator))


def _gray(images: torch.Tensor) -> torch.Tensor:
    r, g, b = images.unbind(dim=-3)
    return (_GRAY[0] * r + _GRAY[1] * g + _GRAY[2] * b).unsqueeze(-3)


def _rotate_hue(images: torch.Tensor, turns: float) -> torch.Tensor:
    """Rotate the hue by ``turns`` of a full circle in YIQ space (keeps luma)."""
    import torch

    if turns == 0.0:
        return images
    c, s = math.cos(2 * math.pi * turns), math.sin(2 * math.pi * turns)
    to_yiq = torch.tensor(
        [[0.299, 0.587, 0.114], [0.596, -0.274, -0.322], [0.211, -0.523, 0.312]],
        dtype=images.dtype,
    )
    rotate = torch.tensor([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]], dtype=images.dtype)
    matrix = torch.linalg.inv(to_yiq) @ rotate @ to_yiq
    return torch.einsum("ij,...jhw->...ihw", matrix, images)


def _shift(images: torch.Tensor, shift: int, generator: torch.Generator) -> torch.Tensor:
    """Shift a (T, 3, H, W) sequence by one random offset of up to ``shift`` px per axis."""
    import torch

    height, width = images.shape[-2:]
    padded = torch.nn.functional.pad(images, (shift, shift, shift, shift), mode="replicate")
    top, left = (int(v) for v in torch.randint(0, 2 * shift + 1, (2,), generator=generator))
    return padded[..., top : top + height, left : left + width].clone()


def augment_images(
    images: torch.Tensor, generator: torch.Generator, params: ImageAugmentation | None = None
) -> torch.Tensor:
    """Return an augmented copy of one sequence of images.

    Parameters
    ----------
    images : torch.Tensor
        (T, 3, H, W) float in [0, 1].
    generator : torch.Generator
        Source of all random draws (so training is reproducible under a seed).
    params : ImageAugmentation, optional
        Ranges; the reference's defaults if omitted.

    Returns
    -------
    torch.Tensor
        (T, 3, H, W); values are clamped to [0, 1] after each jitter, then noise is added.
    """
    import torch

    p = params or ImageAugmentation()
    out = _shift(images, p.shift, generator) if p.shift else images.clone()
    height, width = out.shape[-2:]
    if float(torch.rand((), generator=generator)) < p.erase_p:
        area = height * width * _uniform(*p.erase_scale, generator)
        log_ratio = _uniform(math.log(p.erase_ratio[0]), math.log(p.erase_ratio[1]), generator)
        ratio = math.exp(log_ratio)
        h = round(math.sqrt(area * ratio))
        w = round(math.sqrt(area / ratio))
        if 0 < h < height and 0 < w < width:
            top = int(torch.randint(0, height - h + 1, (), generator=generator))
            left = int(torch.randint(0, width - w + 1, (), generator=generator))
            out[..., top : top + h, left : left + w] = 0.0
    out = (out * _uniform(*p.brightness, generator)).clamp_(0.0, 1.0)
    mean = _gray(out).mean(dim=(-3, -2, -1), keepdim=True)
    out = ((out - mean) * _uniform(*p.contrast, generator) + mean).clamp_(0.0, 1.0)
    out = _rotate_hue(out, _uniform(*p.hue, generator)).clamp_(0.0, 1.0)
    gray = _gray(out)
    out = ((out - gray) * _uniform(*p.saturation, generator) + gray).clamp_(0.0, 1.0)
    if p.noise_std > 0:
        out = out + p.noise_std * torch.randn(out.shape, generator=generator, dtype=out.dtype)
    return out
