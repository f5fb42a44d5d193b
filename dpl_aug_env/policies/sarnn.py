"""SARNN: spatial attention with a recurrent neural network (deep predictive learning).

The model of Ichiwara et al. (ICRA 2022) as the ``ogata-lab/eipl`` reference implementation
builds it (``github.com/ogata-lab/eipl``, ``eipl/model/SARNN.py`` and ``eipl/layer``; the
code here is written from the facts read there, not copied):

1. a *position encoder* (three 3x3 convolutions, no padding) whose last feature maps end in a
   spatial softmax: k attention points (x, y) in [0, 1], x along columns, y along rows;
2. an *image encoder* of the same shape (its own weights) that keeps k feature maps;
3. an LSTM cell on ``[points (2k), joints (J)]``;
4. a joint head and a point head on the LSTM's hidden state: the next step's joints and
   attention points;
5. a Gaussian heatmap around the predicted points gates the image features, and three 3x3
   transposed convolutions (written as fully padded convolutions) decode the next image.

All tensors are normalised: images in [0, 1] (channel-first RGB), joints by per-joint min/max
(see :class:`~dpl_aug_env.policies.normalization.JointNormalizer`).

Differences from the reference, on purpose: the joint head and the image decoder end without
an activation (the reference ends both in a LeakyReLU; ``RoboManipBaselines`` removes it too),
and the whole-sequence pass :meth:`SARNN.forward_sequence` runs the convolutions of all time
steps in one batch (the LSTM alone is recurrent, so this is exactly the step-by-step
unrolling, only faster).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from typing import Any

import torch
from torch import nn

LSTMState = tuple[torch.Tensor, torch.Tensor]

"""The LSTM cell's ``(h, c)``, each (B, hidden)."""

CONV_PRECISIONS = ("float32", "bfloat16")
"""Arithmetic of the convolutions: ``float32`` (the default), or ``bfloat16`` under CPU
autocast (oneDNN's bf16 kernels, about 1.8x faster training where the CPU has AVX-512 BF16 or
AMX, several times slower where it has neither: :func:`native_bfloat16`). The attention
points' last convolution, the spatial softmax, the LSTM and the heads always run in float32: a
near-argmax softmax (temperature 1e-4) over bf16-rounded features would collapse onto ties."""


def native_bfloat16() -> bool:
    """Whether oneDNN has native bf16 kernels on this CPU (AVX-512 BF16 or AMX).

    Without them bf16 convolutions are emulated: on an AVX2-only CPU a SARNN training step ran
    6.0x slower in bfloat16 than in float32 (``dpl-aug bench train --threads 1``,
    ``results/bench/train_avx2.json``).
    """
    check = getattr(torch.ops.mkldnn, "_is_mkldnn_bf16_supported", None)
    if check is None:
        return False
    try:
        return bool(check())
    except RuntimeError:
        return False


@dataclass(frozen=True)
class SARNNConfig:
    """Architecture of a :class:`SARNN`.

    Attributes
    ----------
    joint_dim : int
        Joints in and out (8 arm joints + gripper opening = 9).
    k_dim : int
        Attention points (and image-feature channels).
    rec_dim : int
        LSTM hidden size.
    image_size : tuple of int
        Input image (height, width) [px].
    channels : tuple of int
        Channels of the first two convolutions of each encoder (the third has ``k_dim``).
    kernel_size : int
        Convolution kernel size (odd); each convolution shrinks the map by ``kernel_size - 1``.
    temperature : float
        Spatial-softmax temperature (1e-4: close to an argmax).
    heatmap_size : float
        Heatmap width: ``exp(-d^2 / heatmap_size)`` with d in normalised map units.
    negative_slope : float
        Slope of the LeakyReLU activations.
    """

    joint_dim: int = 9
    k_dim: int = 5
    rec_dim: int = 50
    image_size: tuple[int, int] = (64, 64)
    channels: tuple[int, int] = (16, 32)
    kernel_size: int = 3
    temperature: float = 1e-4
    heatmap_size: float = 0.1
    negative_slope: float = 0.3

    def __post_init__(self) -> None:
        object.__setattr__(self, "image_size", tuple(int(v) for v in self.image_size))
        object.__setattr__(self, "channels", tuple(int(v) for v in self.channels))
        for name in ("joint_dim", "k_dim", "rec_dim", "kernel_size"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be an int >= 1, got {value!r}")
        if self.kernel_size % 2 != 1:
            raise ValueError(f"kernel_size must be odd, got {self.kernel_size}")
        if len(self.image_size) != 2 or len(self.channels) != 2:
            raise ValueError(
                f"image_size and channels must have two entries, got {self.image_size!r} "
                f"and {self.channels!r}"
            )
        if min(self.channels) < 1:
            raise ValueError(f"channels must be >= 1, got {self.channels!r}")
        if min(self.feature_size) < 2:
            raise ValueError(
                f"image_size {self.image_size} is too small for three {self.kernel_size}x"
                f"{self.kernel_size} convolutions"
            )
        for name in ("temperature", "heatmap_size", "negative_slope"):
            value = getattr(self, name)
            if not math.isfinite(value) or value < 0 or (value == 0 and name != "negative_slope"):
                raise ValueError(f"{name} must be a finite number > 0, got {value!r}")

    @property
    def feature_size(self) -> tuple[int, int]:
        """Height and width of the encoders' feature maps [px] (58 x 58 for 64 x 64)."""
        shrink = 3 * (self.kernel_size - 1)
        return (self.image_size[0] - shrink, self.image_size[1] - shrink)

    def to_dict(self) -> dict[str, Any]:
        """Return plain Python values (lists for tuples): safe for ``torch.load(weights_only)``."""
        out = asdict(self)
        out["image_size"] = list(self.image_size)
        out["channels"] = list(self.channels)
        return out

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> SARNNConfig:
        """Build from :meth:`to_dict`'s output.

        Raises
        ------
        ValueError
            Unknown keys or invalid values.
        """
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f"unknown SARNN config keys {unknown}; known: {sorted(known)}")
        return cls(**values)


def _grid(n: int, device: torch.device | None = None) -> torch.Tensor:
    """Normalised pixel coordinates ``linspace(0, 1, n)``, shape (n,)."""
    return torch.linspace(0.0, 1.0, n, device=device)


class SpatialSoftmax(nn.Module):
    """Feature maps to attention points: the expected pixel position under a softmax.

    Parameters
    ----------
    height, width : int
        Feature-map size [px].
    temperature : float
        The logits are divided by it before the softmax over all pixels of a channel.

    Notes
    -----
    Input (B, k, H, W); output (B, k, 2) as (x, y) in [0, 1]: x along the columns, y along the
    rows (``linspace(0, 1, .)`` over the pixel centres). Each point is a convex combination of
    the grid, so it always lies inside [0, 1].
    """

    def __init__(self, height: int, width: int, temperature: float) -> None:
        super().__init__()
        self.height, self.width = height, width
        self.inv_temperature = 1.0 / temperature
        self.register_buffer("grid_x", _grid(width), persistent=False)
        self.register_buffer("grid_y", _grid(height), persistent=False)

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        """Return the attention points (B, k, 2) of ``features`` (B, k, H, W)."""
        b, k, h, w = features.shape
        if (h, w) != (self.height, self.width):
            raise ValueError(
                f"feature maps must be {self.height}x{self.width}, got {h}x{w} (the image size "
                "must match the model's image_size)"
            )
        if features.requires_grad:
            features.register_hook(flush_denormals)
        attention = torch.softmax(features.reshape(b, k, h * w) * self.inv_temperature, dim=-1)
        attention = attention.reshape(b, k, h, w)
        x = (attention.sum(dim=2) * self.grid_x).sum(dim=-1)
        y = (attention.sum(dim=3) * self.grid_y).sum(dim=-1)
        return torch.stack((x, y), dim=-1)


def flush_denormals(gradient: torch.Tensor) -> torch.Tensor:
    """Return ``gradient`` with its subnormal entries (below float32's smallest normal) set to 0.

    The spatial softmax's backward multiplies by the attention probabilities; far from a peak
    (a softer softmax, temperature 1e-2) they fall below 1e-38 and a few percent of the
    gradient entries become subnormal. CPUs compute with subnormals many times slower than
    with normal numbers, and the convolution backward that follows took 6x longer per frame
    (measured on one thread). ``torch.set_flush_denormal`` would only cover the calling thread,
    not torch's intra-op threads; zeroing these entries changes the gradient by less than
    1e-38 per entry.
    """
    tiny = torch.finfo(gradient.dtype).tiny
    return gradient.masked_fill(gradient.abs() < tiny, 0.0)


class PointHeatmap(nn.Module):
    """Attention points to unnormalised Gaussian maps: ``exp(-|pos - p|^2 / size)``, peak 1.

    Parameters
    ----------
    height, width : int
        Map size [px], on the same normalised grid as :class:`SpatialSoftmax`.
    size : float
        ``heatmap_size`` (equals 2 sigma^2 in normalised units).

    Notes
    -----
    Input (B, k, 2) points (x, y); output (B, k, H, W). The Gaussian is separable, so it is
    built as the outer product of a row and a column profile.
    """

    def __init__(self, height: int, width: int, size: float) -> None:
        super().__init__()
        self.inv_size = 1.0 / size
        self.register_buffer("grid_x", _grid(width), persistent=False)
        self.register_buffer("grid_y", _grid(height), persistent=False)

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        """Return the heatmaps (B, k, H, W) of ``points`` (B, k, 2)."""
        gx = torch.exp(-((self.grid_x - points[..., 0:1]) ** 2) * self.inv_size)
        gy = torch.exp(-((self.grid_y - points[..., 1:2]) ** 2) * self.inv_size)
        return gy.unsqueeze(-1) * gx.unsqueeze(-2)


def _channels_last(x: torch.Tensor) -> torch.Tensor:
    return x.contiguous(memory_format=torch.channels_last)


def _encoder(cfg: SARNNConfig, act: nn.Module) -> nn.Sequential:
    c1, c2 = cfg.channels
    ks = cfg.kernel_size
    return nn.Sequential(
        nn.Conv2d(3, c1, ks),
        act,
        nn.Conv2d(c1, c2, ks),
        act,
        nn.Conv2d(c2, cfg.k_dim, ks),
        act,
    )


class SARNN(nn.Module):
    """Spatial-attention RNN: predicts the next image, joints and attention points.

    Parameters
    ----------
    config : SARNNConfig, optional
        Architecture; the defaults (64 x 64 RGB, k = 5, hidden 50, 9 joints) have 34,766
        parameters.
    **overrides
        Fields of :class:`SARNNConfig`, applied over ``config``.

    Notes
    -----
    One step, :meth:`forward`: image (B, 3, H, W) in [0, 1] and joints (B, J) normalised, plus
    the LSTM state or ``None`` (zeros). Returns the predicted next image (B, 3, H, W), next
    joints (B, J), the attention points extracted from the input image ``enc_pts`` (B, k, 2),
    the predicted next points ``dec_pts`` (B, k, 2) and the new state.
    """

    def __init__(self, config: SARNNConfig | None = None, **overrides: Any) -> None:
        super().__init__()
        cfg = config or SARNNConfig()
        if overrides:
            cfg = SARNNConfig(**{**cfg.to_dict(), **overrides})
        self.config = cfg
        k, rec, joints = cfg.k_dim, cfg.rec_dim, cfg.joint_dim
        c1, c2 = cfg.channels
        ks = cfg.kernel_size
        act = nn.LeakyReLU(cfg.negative_slope)
        fh, fw = cfg.feature_size
        self.pos_encoder = _encoder(cfg, act)
        self.spatial_softmax = SpatialSoftmax(fh, fw, cfg.temperature)
        self.im_encoder = _encoder(cfg, act)
        self.rec = nn.LSTMCell(2 * k + joints, rec)
        self.joint_decoder = nn.Linear(rec, joints)
        self.point_decoder = nn.Sequential(nn.Linear(rec, 2 * k), act)
        self.heatmap = PointHeatmap(fh, fw, cfg.heatmap_size)
        # A stride-1 transposed convolution is a convolution with full padding (its weights
        # flipped and transposed); the convolution form runs faster on CPU (oneDNN).
        pad = ks - 1
        self.im_decoder = nn.Sequential(
            nn.Conv2d(k, c2, ks, padding=pad),
            act,
            nn.Conv2d(c2, c1, ks, padding=pad),
            act,
            nn.Conv2d(c1, 3, ks, padding=pad),
        )
        self.conv_precision = "float32"
        self.reset_parameters()
        # oneDNN runs these small convolutions 1.5-2x faster on channels-last tensors.
        self.to(memory_format=torch.channels_last)

    def reset_parameters(self) -> None:
        """Initialise like Keras (as the reference implementation).

        Xavier-uniform weights, orthogonal recurrent weights, zero biases.
        """
        for module in self.modules():
            if isinstance(module, nn.LSTMCell):
                nn.init.xavier_uniform_(module.weight_ih)
                nn.init.orthogonal_(module.weight_hh)
                nn.init.zeros_(module.bias_ih)
                nn.init.zeros_(module.bias_hh)
            elif isinstance(module, nn.Conv2d | nn.Linear):
                nn.init.xavier_uniform_(module.weight)
                if module.bias is not None:
                    nn.init.zeros_(module.bias)

    def set_conv_precision(self, precision: str) -> SARNN:
        """Choose the convolutions' arithmetic, one of :data:`CONV_PRECISIONS`; returns self.

        Not part of the checkpoint: weights stay float32 either way.
        """
        if precision not in CONV_PRECISIONS:
            raise ValueError(
                f"unknown conv precision {precision!r}; choose one of {CONV_PRECISIONS}"
            )
        self.conv_precision = precision
        return self

    def _conv_autocast(self) -> torch.autocast:
        return torch.autocast(
            "cpu", dtype=torch.bfloat16, enabled=self.conv_precision == "bfloat16"
        )

    # ------------------------------------------------------------------ building blocks
    def encode_points(self, image: torch.Tensor) -> torch.Tensor:
        """Attention points (B, k, 2) in [0, 1] of images (B, 3, H, W)."""
        if self.conv_precision == "float32":
            return self.spatial_softmax(self.pos_encoder(_channels_last(image)))
        with self._conv_autocast():
            hidden = self.pos_encoder[:4](_channels_last(image))
        return self.spatial_softmax(self.pos_encoder[4:](hidden.float()))

    def encode_features(self, image: torch.Tensor) -> torch.Tensor:
        """Image features (B, k, H', W') of images (B, 3, H, W)."""
        if self.conv_precision == "float32":
            return self.im_encoder(_channels_last(image))
        with self._conv_autocast():
            return self.im_encoder(_channels_last(image)).float()

    def recurrent_step(
        self, points: torch.Tensor, joints: torch.Tensor, state: LSTMState | None
    ) -> tuple[torch.Tensor, torch.Tensor, LSTMState]:
        """One LSTM step: points (B, k, 2) and joints (B, J) to next joints, next points, state.

        Returns
        -------
        y_joint : torch.Tensor
            (B, J) the predicted next joints (normalised).
        dec_pts : torch.Tensor
            (B, k, 2) the predicted next attention points.
        state : tuple of torch.Tensor
            The new ``(h, c)``.
        """
        x = torch.cat((points.flatten(1), joints), dim=-1)
        h, c = self.rec(x, state)
        y_joint = self.joint_decoder(h)
        dec_pts = self.point_decoder(h).view(points.shape)
        return y_joint, dec_pts, (h, c)

    def recurrent_sequence(
        self, points: torch.Tensor, joints: torch.Tensor, state: LSTMState | None = None
    ) -> tuple[torch.Tensor, torch.Tensor, LSTMState]:
        """Unroll the LSTM and the heads over given attention points (teacher forcing).

        Parameters
        ----------
        points : torch.Tensor
            (B, T, k, 2) attention points in [0, 1] (e.g. :meth:`encode_points` of each frame).
        joints : torch.Tensor
            (B, T, J) normalised joints.
        state : tuple of torch.Tensor, optional
            Initial LSTM state (zeros if omitted).

        Returns
        -------
        y_joint : torch.Tensor
            (B, T, J) step t's prediction of the joints at t + 1.
        dec_pts : torch.Tensor
            (B, T, k, 2) step t's prediction of the points at t + 1.
        state : tuple of torch.Tensor
            The state after the last step.
        """
        b, t = points.shape[:2]
        x = torch.cat((points.flatten(2), joints), dim=-1)
        if state is None:
            zeros = x.new_zeros(1, b, self.config.rec_dim)
            initial = (zeros, zeros)
        else:
            initial = (state[0][None], state[1][None])
        hidden, (h, c) = torch.func.functional_call(
            self._sequence_lstm, self._sequence_lstm_weights(), (x, initial)
        )
        y_joint = self.joint_decoder(hidden)
        dec_pts = self.point_decoder(hidden).view(b, t, self.config.k_dim, 2)
        return y_joint, dec_pts, (h[0], c[0])

    @property
    def _sequence_lstm(self) -> nn.LSTM:
        """A one-layer :class:`torch.nn.LSTM` shaped like ``rec``, run with ``rec``'s weights.

        The same equations as the cell stepped over time, in one fused kernel (24.5x faster
        forward and backward than a Python loop over the cell for 330 steps on 2 threads,
        ``studies/recurrent_speedup/run.py``); kept outside the module's registry so that it adds
        nothing to the state dict.
        """
        lstm = self.__dict__.get("_lstm_template")
        if lstm is None:
            # On the meta device: its own weights are never used, and drawing them would move
            # torch's global random stream.
            lstm = nn.LSTM(
                self.rec.input_size, self.rec.hidden_size, batch_first=True, device="meta"
            )
            self.__dict__["_lstm_template"] = lstm
        return lstm

    def _sequence_lstm_weights(self) -> dict[str, torch.Tensor]:
        return {
            "weight_ih_l0": self.rec.weight_ih,
            "weight_hh_l0": self.rec.weight_hh,
            "bias_ih_l0": self.rec.bias_ih,
            "bias_hh_l0": self.rec.bias_hh,
        }

    def decode_image(self, features: torch.Tensor, dec_pts: torch.Tensor) -> torch.Tensor:
        """Next image (B, 3, H, W) from image features (B, k, H', W') gated around ``dec_pts``."""
        gated = _channels_last(features * self.heatmap(dec_pts))
        if self.conv_precision == "float32":
            return self.im_decoder(gated)
        with self._conv_autocast():
            return self.im_decoder(gated).float()

    # ------------------------------------------------------------------ passes
    def forward(
        self, image: torch.Tensor, joints: torch.Tensor, state: LSTMState | None = None
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, LSTMState]:
        """One step; see the class notes for shapes."""
        enc_pts = self.encode_points(image)
        features = self.encode_features(image)
        y_joint, dec_pts, state = self.recurrent_step(enc_pts, joints, state)
        y_image = self.decode_image(features, dec_pts)
        return y_image, y_joint, enc_pts, dec_pts, state

    def forward_sequence(
        self,
        images: torch.Tensor,
        joints: torch.Tensor,
        state: LSTMState | None = None,
        decode_images: bool | torch.Tensor = True,
    ) -> tuple[torch.Tensor | None, torch.Tensor, torch.Tensor, torch.Tensor, LSTMState]:
        """Unroll over whole sequences with teacher forcing (inputs given at every step).

        Parameters
        ----------
        images : torch.Tensor
            (B, T, 3, H, W) in [0, 1].
        joints : torch.Tensor
            (B, T, J) normalised.
        state : tuple of torch.Tensor, optional
            Initial LSTM state (zeros if omitted).
        decode_images : bool or torch.Tensor
            Also run the image encoder and decoder (False: skip them); a 1-d tensor of step
            indices runs them for those steps only (e.g. a random subset for the image loss).

        Returns
        -------
        y_image : torch.Tensor or None
            (B, T, 3, H, W): step t's prediction of frame t + 1; (B, S, 3, H, W) for S selected
            steps; None with ``decode_images=False``.
        y_joint : torch.Tensor
            (B, T, J): step t's prediction of the joints at t + 1.
        enc_pts, dec_pts : torch.Tensor
            (B, T, k, 2): points extracted from frame t, and predicted for t + 1.
        state : tuple of torch.Tensor
            The state after the last step.

        Notes
        -----
        The convolutions of all B x T frames run as one batch: only the LSTM depends on the
        previous step, so this equals calling :meth:`forward` step by step.
        """
        b, t = images.shape[:2]
        flat = images.reshape(b * t, *images.shape[2:])
        enc_pts = self.encode_points(flat).view(b, t, self.config.k_dim, 2)
        y_joint, dec_pts, state = self.recurrent_sequence(enc_pts, joints, state)
        y_image = None
        if isinstance(decode_images, torch.Tensor):
            steps = decode_images.to(torch.long)
            chosen = images[:, steps].reshape(-1, *images.shape[2:])
            features = self.encode_features(chosen)
            y_image = self.decode_image(
                features, dec_pts[:, steps].reshape(-1, self.config.k_dim, 2)
            )
            y_image = y_image.view(b, len(steps), *y_image.shape[1:])
        elif decode_images:
            features = self.encode_features(flat)
            y_image = self.decode_image(features, dec_pts.reshape(b * t, -1, 2))
            y_image = y_image.view(b, t, *y_image.shape[1:])
        return y_image, y_joint, enc_pts, dec_pts, state  # type: ignore[return-value]


def count_parameters(model: nn.Module) -> int:
    """Return the number of trainable parameters of ``model``."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad)
