"""The SARNN policy wrapper: closed-loop joint targets and the MPC reference (Algorithm 1).

:class:`SARNNPolicy` takes observation dicts (``pixels`` (H, W, 3) uint8, ``agent_pos`` (J,)
float) as ``GarmentPickPlace`` returns them; it imports neither Gymnasium nor MuJoCo.

Fast inference path: :meth:`SARNNPolicy.act` needs only the next joints, which depend on the
attention points and the joints, not on the image features: the image encoder and the image
decoder (two thirds of the network's arithmetic) run only when their output is used (image
input mixing, image-recursive references). Tensors are channels-last (as a uint8 HWC frame
already is), the calls run under ``torch.inference_mode`` on a fixed thread count, and the
points-mode reference replaces the encoder on recursive steps by the predicted points, so each
of those steps is one LSTM step.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from dpl_aug_env.policies.checkpoint import Checkpoint, load_checkpoint
from dpl_aug_env.policies.sarnn import SARNN, LSTMState

REFERENCE_MODES = ("points", "image")
"""How :meth:`SARNNPolicy.reference` recurses after its first step: ``points`` feeds the
predicted attention points and joints back into the LSTM (no image path); ``image`` feeds the
predicted image and joints back through the whole network (the paper's Algorithm 1 read
literally)."""


@contextlib.contextmanager
def _threads(n: int | None) -> Iterator[None]:
    if n is None or torch.get_num_threads() == n:
        yield
        return
    previous = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(previous)


class SARNNPolicy:
    """Run a trained SARNN closed-loop: ``reset()``, ``act(obs)``, ``reference(obs, horizon)``.

    Parameters
    ----------
    checkpoint : str, pathlib.Path or Checkpoint, optional
        The checkpoint; the packaged one if omitted.
    joint_mix : float or sequence of float
        Input mixing of the joints (scalar or per joint): the model's joint input is
        ``joint_mix * observed + (1 - joint_mix) * previous prediction`` (normalised units).
        1 uses only the observation.
    image_mix : float
        The same for the image; below 1 the image decoder runs at every step.
    clip : bool
        Clip predicted joints to the normalisation range (the training data's min/max plus
        margin): the outputs are unbounded.
    reference_mode : str
        Default mode of :meth:`reference`, one of :data:`REFERENCE_MODES`.
    threads : int or None
        Torch threads during a call (restored afterwards); None: leave torch's setting.

    Notes
    -----
    Time base: one call per policy period (0.1 s). ``act(obs_t)`` returns the prediction of
    the joints at t + 1, which is the target to send for step t. Units are physical (arm
    joints [rad], gripper opening [m]).
    """

    def __init__(
        self,
        checkpoint: str | Path | Checkpoint | None = None,
        *,
        joint_mix: float | Sequence[float] = 1.0,
        image_mix: float = 1.0,
        clip: bool = True,
        reference_mode: str = "points",
        threads: int | None = 1,
    ) -> None:
        ckpt = checkpoint if isinstance(checkpoint, Checkpoint) else load_checkpoint(checkpoint)
        self.checkpoint = ckpt
        self.model: SARNN = ckpt.build_model()
        for p in self.model.parameters():
            p.requires_grad_(False)
        cfg = self.model.config
        self.config = cfg
        self.normalizer = ckpt.normalizer
        mix = np.broadcast_to(np.asarray(joint_mix, dtype=np.float32), (cfg.joint_dim,))
        if not np.all((mix >= 0) & (mix <= 1)):
            raise ValueError(f"joint_mix must lie in [0, 1], got {joint_mix!r}")
        if not 0.0 <= image_mix <= 1.0:
            raise ValueError(f"image_mix must lie in [0, 1], got {image_mix!r}")
        if reference_mode not in REFERENCE_MODES:
            raise ValueError(
                f"reference_mode must be one of {REFERENCE_MODES}, got {reference_mode!r}"
            )
        self.joint_mix = torch.from_numpy(mix.copy())
        self.image_mix = float(image_mix)
        self.clip = bool(clip)
        self.reference_mode = reference_mode
        self.threads = threads
        self._low, self._scale = self.normalizer.torch_scale()
        self._state: LSTMState | None = None
        self._prev_joint: torch.Tensor | None = None
        self._prev_image: torch.Tensor | None = None
        self.last_enc_points: np.ndarray | None = None
        """Attention points (k, 2) extracted from the last observed image, (x, y) in [0, 1]."""
        self.last_dec_points: np.ndarray | None = None
        """Attention points (k, 2) predicted for the next image."""
        self.last_image: np.ndarray | None = None
        """Predicted next image (H, W, 3) float32 in [0, 1], when the image path ran."""

    @classmethod
    def load(cls, path: str | Path | None = None, **options: Any) -> SARNNPolicy:
        """Load a checkpoint (the packaged one if ``path`` is None); see the class for options."""
        return cls(path, **options)

    # ------------------------------------------------------------------ conversions
    def _image(self, pixels: Any) -> torch.Tensor:
        """(B, H, W, 3) uint8 or float [0, 1] to (B, 3, H, W) float32 channels-last."""
        array = np.asarray(pixels)
        height, width = self.config.image_size
        if array.ndim != 4 or array.shape[1:] != (height, width, 3):
            raise ValueError(
                f"pixels must be ({height}, {width}, 3) (the model's image size), got shape "
                f"{array.shape[1:] if array.ndim == 4 else array.shape}"
            )
        tensor = torch.from_numpy(np.ascontiguousarray(array)).permute(0, 3, 1, 2)
        if tensor.dtype == torch.uint8:
            return tensor.to(torch.float32).mul_(1.0 / 255.0)
        return tensor.to(torch.float32)

    def _joints(self, agent_pos: Any) -> torch.Tensor:
        array = np.asarray(agent_pos, dtype=np.float32)
        if array.ndim != 2 or array.shape[1] != self.config.joint_dim:
            raise ValueError(
                f"agent_pos must have {self.config.joint_dim} entries per observation, got "
                f"shape {array.shape[1:] if array.ndim == 2 else array.shape}"
            )
        if not np.all(np.isfinite(array)):
            raise ValueError("agent_pos contains NaN or inf")
        return (torch.from_numpy(array) - self._low) / self._scale

    def _to_physical(self, y_joint: torch.Tensor) -> np.ndarray:
        return (y_joint * self._scale + self._low).numpy().astype(np.float32)

    @staticmethod
    def _batched(obs: Mapping[str, Any]) -> tuple[Any, Any]:
        try:
            pixels, joints = obs["pixels"], obs["agent_pos"]
        except (KeyError, TypeError):
            raise ValueError(
                "the observation must be a dict with 'pixels' (H, W, 3) and 'agent_pos' (J,); "
                "make the env with obs_mode='pixels' or 'privileged'"
            ) from None
        return np.asarray(pixels)[None], np.asarray(joints)[None]

    # ------------------------------------------------------------------ one step
    def _step(
        self,
        image: torch.Tensor,
        joints: torch.Tensor,
        state: LSTMState | None,
        decode: bool,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, LSTMState, torch.Tensor | None]:
        """One network step; the image path only when ``decode``.

        Returns normalised next joints (clipped to [0, 1] if ``clip``), points extracted,
        points predicted, the new state and the predicted image (clamped to [0, 1]) or None.
        """
        model = self.model
        enc = model.encode_points(image)
        features = model.encode_features(image) if decode else None
        y_joint, dec, state = model.recurrent_step(enc, joints, state)
        if self.clip:
            y_joint = y_joint.clamp(0.0, 1.0)
        y_image = None
        if features is not None:
            y_image = model.decode_image(features, dec).clamp_(0.0, 1.0)
        return y_joint, enc, dec, state, y_image

    def _mix(
        self,
        image: torch.Tensor,
        joints: torch.Tensor,
        prev_image: torch.Tensor | None,
        prev_joint: torch.Tensor | None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        if prev_joint is not None:
            joints = self.joint_mix * joints + (1 - self.joint_mix) * prev_joint
        if prev_image is not None and self.image_mix < 1.0:
            image = self.image_mix * image + (1 - self.image_mix) * prev_image
        return image, joints

    def _record(self, enc: torch.Tensor, dec: torch.Tensor, y_image: torch.Tensor | None) -> None:
        self.last_enc_points = enc[0].numpy().copy()
        self.last_dec_points = dec[0].numpy().copy()
        self.last_image = None if y_image is None else y_image[0].permute(1, 2, 0).numpy().copy()

    # ------------------------------------------------------------------ public API
    def reset(self) -> None:
        """Start a new episode: zero LSTM state, no previous prediction."""
        self._state = None
        self._prev_joint = None
        self._prev_image = None
        self.last_enc_points = None
        self.last_dec_points = None
        self.last_image = None

    def act(self, obs: Mapping[str, Any]) -> np.ndarray:
        """Advance one policy period and return the joint targets for this step.

        Parameters
        ----------
        obs : dict
            ``pixels`` (H, W, 3) uint8 (or float in [0, 1]) and ``agent_pos`` (J,) in physical
            units.

        Returns
        -------
        numpy.ndarray
            (J,) float32: the predicted joints at t + 1 [rad, gripper m].
        """
        pixels, agent_pos = self._batched(obs)
        with _threads(self.threads), torch.inference_mode():
            image, joints = self._mix(
                self._image(pixels), self._joints(agent_pos), self._prev_image, self._prev_joint
            )
            y_joint, enc, dec, self._state, y_image = self._step(
                image, joints, self._state, decode=self.image_mix < 1.0
            )
            self._prev_joint, self._prev_image = y_joint, y_image
            self._record(enc, dec, y_image)
            return self._to_physical(y_joint)[0]

    def reference(
        self,
        obs: Mapping[str, Any],
        horizon: int,
        *,
        advance: bool = False,
        mode: str | None = None,
    ) -> np.ndarray:
        """Predict the next ``horizon`` waypoints by recursion (the paper's Algorithm 1).

        The first step is :meth:`act`'s (observation, input mixing, carried state); each
        further step feeds the previous prediction back as the input, on a copy of the LSTM
        state.

        Parameters
        ----------
        obs : dict
            As for :meth:`act`.
        horizon : int
            Waypoints to predict (>= 1), one policy period apart (the wrapper plays them
            ``policy_period / speed`` apart).
        advance : bool
            Commit the first step as :meth:`act` would (then row 0 is the step's target and the
            policy moves on); False leaves the policy's state untouched.
        mode : str, optional
            One of :data:`REFERENCE_MODES`; default ``self.reference_mode``.

        Returns
        -------
        numpy.ndarray
            (horizon, J) float32 waypoints [rad, gripper m]; row 0 equals what ``act(obs)``
            returns from the same state.
        """
        if isinstance(horizon, bool) or not isinstance(horizon, int | np.integer) or horizon < 1:
            raise ValueError(f"horizon must be an int >= 1, got {horizon!r}")
        mode = mode or self.reference_mode
        if mode not in REFERENCE_MODES:
            raise ValueError(f"mode must be one of {REFERENCE_MODES}, got {mode!r}")
        pixels, agent_pos = self._batched(obs)
        image_path = mode == "image" and horizon > 1
        out = torch.empty((horizon, self.config.joint_dim))
        with _threads(self.threads), torch.inference_mode():
            image, joints = self._mix(
                self._image(pixels), self._joints(agent_pos), self._prev_image, self._prev_joint
            )
            decode = image_path or self.image_mix < 1.0
            y_joint, enc, dec, state, y_image = self._step(image, joints, self._state, decode)
            if advance:
                self._state, self._prev_joint, self._prev_image = state, y_joint, y_image
                self._record(enc, dec, y_image)
            out[0] = y_joint[0]
            for i in range(1, horizon):
                if image_path:
                    assert y_image is not None
                    y_joint, _, dec, state, y_image = self._step(
                        y_image, y_joint, state, decode=i < horizon - 1
                    )
                else:
                    y_joint, dec, state = self.model.recurrent_step(dec, y_joint, state)
                    if self.clip:
                        y_joint = y_joint.clamp(0.0, 1.0)
                out[i] = y_joint[0]
            return self._to_physical(out)

    def predict(
        self,
        observation: Mapping[str, Any],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...]]:
        """Stable-Baselines3-style prediction; stateless: the recurrent state is passed in/out.

        Parameters
        ----------
        observation : dict
            One observation (``pixels`` (H, W, 3), ``agent_pos`` (J,)) or a batch
            (``pixels`` (N, H, W, 3), ``agent_pos`` (N, J)), as a vectorised env gives them.
        state : tuple of numpy.ndarray, optional
            The state returned by the previous call (``h``, ``c``, previous joint prediction,
            a flag of whether there is one, and the previous image prediction when
            ``image_mix < 1``); None: a new episode for every env.
        episode_start : numpy.ndarray, optional
            (N,) bool: envs whose episode starts now get a fresh state.
        deterministic : bool
            Ignored: the policy is deterministic.

        Returns
        -------
        actions : numpy.ndarray
            (J,) or (N, J) float32 joint targets.
        state : tuple of numpy.ndarray
            The new state, to pass to the next call.
        """
        del deterministic
        pixels, agent_pos = np.asarray(observation["pixels"]), np.asarray(observation["agent_pos"])
        single = agent_pos.ndim == 1
        if single:
            pixels, agent_pos = pixels[None], agent_pos[None]
        n = len(agent_pos)
        cfg = self.config
        with _threads(self.threads), torch.inference_mode():
            image, joints = self._image(pixels), self._joints(agent_pos)
            if state is None:
                h = torch.zeros(n, cfg.rec_dim)
                c = torch.zeros(n, cfg.rec_dim)
                prev_joint = torch.zeros(n, cfg.joint_dim)
                has_prev = torch.zeros(n, dtype=torch.bool)
                prev_image = torch.zeros(n, 3, *cfg.image_size)
            else:
                h, c, prev_joint, has_prev = (torch.as_tensor(np.asarray(s)) for s in state[:4])
                prev_image = (
                    torch.as_tensor(np.asarray(state[4]))
                    if len(state) > 4
                    else torch.zeros(n, 3, *cfg.image_size)
                )
                h, c, prev_joint = h.clone(), c.clone(), prev_joint.clone()
                has_prev = has_prev.clone().to(torch.bool)
            if episode_start is not None:
                start = torch.as_tensor(np.asarray(episode_start, dtype=bool).reshape(n))
                h[start], c[start], has_prev[start] = 0.0, 0.0, False
            mix_j = torch.where(has_prev[:, None], self.joint_mix, torch.ones(()))
            joints = mix_j * joints + (1 - mix_j) * prev_joint
            decode = self.image_mix < 1.0
            if decode:
                mix_i = torch.where(has_prev, self.image_mix, 1.0)[:, None, None, None]
                image = mix_i * image + (1 - mix_i) * prev_image
            y_joint, _, _, (h, c), y_image = self._step(image, joints, (h, c), decode)
            actions = self._to_physical(y_joint)
            new_state: tuple[np.ndarray, ...] = (
                h.numpy().copy(),
                c.numpy().copy(),
                y_joint.numpy().copy(),
                np.ones(n, dtype=bool),
            )
            if y_image is not None:
                new_state = (*new_state, y_image.contiguous().numpy().copy())
        return (actions[0] if single else actions), new_state
