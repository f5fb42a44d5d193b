"""Figures of the paper's experiment, as PNG files (matplotlib, the ``plots`` extra).

- :func:`plot_joint_angles`: the paper's Figure 4, joint angles at the original speed and at the
  sped-up speed, measured against the MPC's target (setpoint) and the reference waypoints;
- :func:`plot_acc_jerk`: the paper's Figure 5, acceleration and jerk of the same sped-up motion
  under linear interpolation and under MPC.

Both take traces as returned by :func:`dpl_aug_env.table1.run_table1`: ``{"log": tick log,
"reference": (T, 8) array}``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from dpl_aug_env.metrics import derivatives
from dpl_aug_env.robot import ARM_JOINT_NAMES


def _pyplot():
    try:
        import matplotlib
    except ImportError as error:
        raise ImportError(
            "the figures need matplotlib: pip install 'dpl-aug-env[plots]'"
        ) from error
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _elapsed(log: dict[str, np.ndarray], dt: float) -> np.ndarray:
    return log["time"] - log["time"][0] + dt


def plot_joint_angles(
    original: dict[str, Any],
    fast: dict[str, Any],
    path: str | Path,
    labels: tuple[str, str] = ("linear 1x", "mpc 2x"),
    joints: tuple[int, ...] = (0, 1, 3, 5),
    dt: float = 0.005,
) -> Path:
    """Write Figure 4: joint angles [rad] over time [s], original speed vs sped up.

    Parameters
    ----------
    original, fast : dict
        Traces at the original speed and the sped-up speed (same seed).
    path : str or Path
        PNG file to write.
    labels : tuple of str
        Legend names of the two traces.
    joints : tuple of int
        Joints to draw, one panel each.
    dt : float
        Control period of the logs [s].
    """
    plt = _pyplot()
    fig, axes = plt.subplots(len(joints), 1, figsize=(8, 2.1 * len(joints)), sharex=True)
    axes = np.atleast_1d(axes)
    t_orig, t_fast = _elapsed(original["log"], dt), _elapsed(fast["log"], dt)
    for ax, j in zip(axes, joints, strict=True):
        ax.plot(t_orig, original["log"]["position"][:, j], color="0.6", lw=1.2, label=labels[0])
        ax.plot(
            t_fast,
            fast["reference"][:, j],
            color="tab:green",
            lw=0.8,
            ls=":",
            label=f"{labels[1]} reference",
        )
        ax.plot(
            t_fast,
            fast["log"]["setpoint_position"][:, j],
            color="tab:orange",
            lw=1.0,
            ls="--",
            label=f"{labels[1]} MPC target",
        )
        ax.plot(
            t_fast,
            fast["log"]["position"][:, j],
            color="tab:blue",
            lw=1.0,
            label=f"{labels[1]} measured",
        )
        ax.set_ylabel(f"{ARM_JOINT_NAMES[j]}\n[rad]", fontsize=8)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, ncol=2, loc="best")
    axes[-1].set_xlabel("time [s]")
    fig.suptitle("Joint angles: original speed vs sped up (measured, MPC target, reference)")
    fig.tight_layout()
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(target, dpi=110)
    plt.close(fig)
    return target


def plot_acc_jerk(
    linear: dict[str, Any],
    mpc: dict[str, Any],
    path: str | Path,
    labels: tuple[str, str] = ("linear 2x", "mpc 2x"),
    joint: int | None = None,
    dt: float = 0.005,
) -> Path:
    """Write Figure 5: acceleration [rad/s²] and jerk [rad/s³] over time, linear vs MPC.

    Parameters
    ----------
    linear, mpc : dict
        Traces of the same seed and speed under the two smoothers.
    path : str or Path
        PNG file to write.
    labels : tuple of str
        Legend names.
    joint : int, optional
        Joint to draw; default the one with the largest mean |a| under linear interpolation.
    dt : float
        Control period of the logs [s].
    """
    plt = _pyplot()
    _, acc_lin, jerk_lin = derivatives(linear["log"]["position"], dt)
    _, acc_mpc, jerk_mpc = derivatives(mpc["log"]["position"], dt)
    if joint is None:
        joint = int(np.argmax(np.abs(acc_lin).mean(axis=0)))
    t_lin, t_mpc = _elapsed(linear["log"], dt), _elapsed(mpc["log"], dt)
    fig, (ax_a, ax_j) = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    ax_a.plot(t_lin, acc_lin[:, joint], color="tab:red", lw=0.7, label=labels[0])
    ax_a.plot(t_mpc, acc_mpc[:, joint], color="tab:blue", lw=0.9, label=labels[1])
    ax_a.set_ylabel("acceleration [rad/s²]")
    ax_j.plot(t_lin, jerk_lin[:, joint], color="tab:red", lw=0.7, label=labels[0])
    ax_j.plot(t_mpc, jerk_mpc[:, joint], color="tab:blue", lw=0.9, label=labels[1])
    ax_j.set_ylabel("jerk [rad/s³]")
    ax_j.set_xlabel("time [s]")
    for ax in (ax_a, ax_j):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="upper right")
    fig.suptitle(f"Acceleration and jerk of {ARM_JOINT_NAMES[joint]} (measured)")
    fig.tight_layout()
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(target, dpi=110)
    plt.close(fig)
    return target
