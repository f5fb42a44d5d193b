"""The open-loop replay baseline: recorded actions played whatever the policy observes."""

from __future__ import annotations

from typing import Any

import numpy as np


class ReplayPolicy:
    """Plays recorded actions open loop, one per step, whatever it observes.

    Parameters
    ----------
    actions : numpy.ndarray
        (T, 9) actions [rad, gripper m]; after the last one it is held.
    """

    def __init__(self, actions: np.ndarray) -> None:
        actions = np.asarray(actions, dtype=np.float32)
        if actions.ndim != 2 or actions.shape[0] < 1:
            raise ValueError(f"actions must be (T, dim) with T >= 1, got {actions.shape}")
        self.actions = actions
        self._step = 0

    def reset(self) -> None:
        """Start from the first action."""
        self._step = 0

    @property
    def done(self) -> bool:
        """Whether every recorded action was played (the end of its plan)."""
        return self._step >= self.actions.shape[0]

    def act(self, obs: Any = None) -> np.ndarray:
        """Return the next recorded action (the observation is not used)."""
        row = self.actions[min(self._step, self.actions.shape[0] - 1)]
        self._step += 1
        return row.copy()

    def reference(self, obs: Any = None, horizon: int = 1, *, advance: bool = False) -> np.ndarray:
        """Return the next ``horizon`` recorded actions (the last one repeated past the end)."""
        rows = np.minimum(np.arange(self._step, self._step + horizon), self.actions.shape[0] - 1)
        if advance:
            self._step += 1
        return self.actions[rows].copy()


__all__ = ["ReplayPolicy"]
