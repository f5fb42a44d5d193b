"""Playback settings: the speed, smoother, preview and smoother options a policy is played with."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym

from dpl_aug_env.validation import check_positive_int, check_speed

__all__ = ["MPC_PREVIEW", "Playback"]

MPC_PREVIEW = 5
"""The MPC's preview [waypoints] of every command that plays a policy through the MPC: the one
Table I and the 2x evaluations of v1's default SARNN use (and the smoother's own tuning on the
demonstrator). An earlier v1 checkpoint's Table I used 3, chosen in closed loop on that policy;
the smoothing page of the docs has both."""


@dataclass(frozen=True)
class Playback:
    """How a policy is played: speed, smoother, preview and smoother options, travelling together.

    The one settings object of every command and function that plays a policy through
    :class:`~dpl_aug_env.wrappers.SpeedSmoothingWrapper`; ``None`` in its place is the bare env.

    Attributes
    ----------
    speed : float
        Speed multiplier of the waypoints (1: the policy's own pace).
    smoother : str
        Smoother name (:func:`dpl_aug_env.smoothing.list_smoothers`).
    preview : int
        Waypoints per step: with ``preview > 1`` a policy with ``reference`` (the SARNN) gives
        its recursive prediction, which the MPC tracks.
    options : dict
        Keyword options of the smoother (e.g. ``{"solver": "osqp"}`` for ``mpc``).
    """

    speed: float = 1.0
    smoother: str = "mpc"
    preview: int = MPC_PREVIEW
    options: Mapping[str, Any] = field(default_factory=dict)

    @classmethod
    def resolve(
        cls,
        speed: float = 1.0,
        smoother: str | None = None,
        preview: int | None = None,
        options: Mapping[str, Any] | None = None,
    ) -> Playback | None:
        """Return the playback of a speed, a smoother, a preview and options, or None.

        No smoother at speed 1 is the bare env (None); another speed without a smoother is
        linear interpolation; the preview defaults to :data:`MPC_PREVIEW` waypoints for
        ``mpc``, else 1, as in every command (``dpl_aug_env.cli.args.playback_from_args``).

        Raises
        ------
        ValueError
            Options, or a preview at 1x, without a smoother; a speed outside the wrapper's
            range; an unknown smoother (the message lists the known ones); a preview below 1.
        """
        from dpl_aug_env.smoothing import list_smoothers

        speed = check_speed(speed)
        if smoother is None:
            if options:
                raise ValueError("smoother options need a smoother (e.g. smoother='mpc')")
            if preview is not None and speed == 1.0:
                raise ValueError("a preview needs a smoother (e.g. smoother='mpc')")
            if speed == 1.0:
                return None
            smoother = "linear"
        if smoother not in list_smoothers():
            raise ValueError(
                f"unknown smoother {smoother!r}; known smoothers: {', '.join(list_smoothers())}"
            )
        if preview is None:
            preview = MPC_PREVIEW if smoother == "mpc" else 1
        check_positive_int(preview, "preview")
        return cls(float(speed), smoother, int(preview), dict(options or {}))

    def wrap(self, env: gym.Env, *, record_ticks: bool = False) -> gym.Env:
        """Return ``env`` inside the wrapper (closing ``env`` if the wrapper cannot be built).

        ``record_ticks=True`` keeps every control tick's log in ``info["ticks"]``.
        """
        from dpl_aug_env.wrappers import SpeedSmoothingWrapper

        try:
            return SpeedSmoothingWrapper(
                env,
                speed=self.speed,
                smoother=self.smoother,
                preview=self.preview,
                record_ticks=record_ticks,
                **dict(self.options),
            )
        except Exception:
            env.close()
            raise

    def settings(self) -> dict[str, Any]:
        """``speed``, ``smoother``, ``preview`` and ``smoother_options``, for the JSON."""
        return {
            "speed": self.speed,
            "smoother": self.smoother,
            "preview": self.preview,
            "smoother_options": dict(self.options),
        }
