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


def _save(fig: Any, plt: Any, path: str | Path) -> Path:
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(target, dpi=110)
    plt.close(fig)
    return target


def rolling_rms(values: np.ndarray, window: int) -> np.ndarray:
    """Centred rolling root mean square of a 1-D signal over ``window`` samples (same length)."""
    window = max(1, min(int(window), values.shape[0]))
    kernel = np.ones(window) / window
    return np.sqrt(np.convolve(values**2, kernel, mode="same"))


def _spans(mask: np.ndarray) -> list[tuple[int, int]]:
    """Index ranges ``[start, stop)`` where ``mask`` is True."""
    edges = np.flatnonzero(np.diff(np.r_[0, mask.astype(int), 0]))
    return list(zip(edges[::2], edges[1::2], strict=True))


def plot_joint_angles(
    original: dict[str, Any],
    fast: dict[str, Any],
    path: str | Path,
    labels: tuple[str, str] = ("linear 1x", "mpc 2x"),
    joints: tuple[int, ...] | None = None,
    dt: float = 0.005,
    title: str | None = None,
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
    joints : tuple of int, optional
        Joints to draw, one panel each; default all 8.
    dt : float
        Control period of the logs [s].
    title : str, optional
        What the traces are (policy, seed); put in the figure's title.
    """
    plt = _pyplot()
    joints = tuple(range(len(ARM_JOINT_NAMES))) if joints is None else tuple(joints)
    columns = 2 if len(joints) > 4 else 1
    rows = -(-len(joints) // columns)
    fig, axes = plt.subplots(rows, columns, figsize=(11 if columns == 2 else 8, 1.9 * rows + 1),
                             sharex=True, squeeze=False)  # fmt: skip
    t_orig, t_fast = _elapsed(original["log"], dt), _elapsed(fast["log"], dt)
    for ax, j in zip(axes.flat, joints, strict=False):
        ax.plot(t_orig, original["log"]["position"][:, j], color="0.6", lw=1.2, label=labels[0])
        ax.plot(t_fast, fast["reference"][:, j], color="tab:green", lw=0.8, ls=":",
                label=f"{labels[1]} reference")  # fmt: skip
        ax.plot(t_fast, fast["log"]["setpoint_position"][:, j], color="tab:orange", lw=1.0,
                ls="--", label=f"{labels[1]} MPC target")  # fmt: skip
        ax.plot(t_fast, fast["log"]["position"][:, j], color="tab:blue", lw=1.0,
                label=f"{labels[1]} measured")  # fmt: skip
        ax.set_ylabel(f"{ARM_JOINT_NAMES[j]}\n[rad]", fontsize=8)
        ax.grid(alpha=0.3)
    for ax in axes.flat[len(joints) :]:
        ax.set_visible(False)
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    handles, names = axes.flat[0].get_legend_handles_labels()
    fig.legend(handles, names, loc="lower center", ncol=4, fontsize=8, frameon=False)
    head = "Joint angles: original speed vs sped up (measured, MPC target, reference)"
    fig.suptitle(head + (f"\n{title}" if title else ""), fontsize=10)
    fig.tight_layout(rect=(0, 0.05, 1, 1))
    return _save(fig, plt, path)


def plot_acc_jerk(
    linear: dict[str, Any],
    mpc: dict[str, Any],
    path: str | Path,
    labels: tuple[str, str] = ("linear 2x", "mpc 2x"),
    joint: int | None = None,
    dt: float = 0.005,
    title: str | None = None,
    window_s: float = 0.1,
    spike_factor: float = 3.0,
) -> Path:
    """Write Figure 5: acceleration [rad/s²] and jerk [rad/s³] over time, linear vs MPC.

    The raw measured traces are drawn thin; over them, bold, their rolling RMS over
    ``window_s`` (what the table's means average), and dashed the MPC's commanded acceleration.
    The y-range is set by the rolling RMS, not by the largest sample. Stretches where the
    measured linear-interpolation trace's rolling RMS exceeds ``spike_factor`` times its mean
    are shaded: bursts of the measured motion (the raw samples there run off the range).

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
    title : str, optional
        What the traces are (policy, seed); put in the figure's title.
    window_s : float
        Window of the rolling RMS [s].
    spike_factor : float
        Threshold of the shaded bursts, in means of the rolling RMS.
    """
    plt = _pyplot()
    _, acc_lin, jerk_lin = derivatives(linear["log"]["position"], dt)
    _, acc_mpc, jerk_mpc = derivatives(mpc["log"]["position"], dt)
    if joint is None:
        joint = int(np.argmax(np.abs(acc_lin).mean(axis=0)))
    window = max(1, round(window_s / dt))
    t_lin, t_mpc = _elapsed(linear["log"], dt), _elapsed(mpc["log"], dt)
    fig, (ax_a, ax_j) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    commanded = mpc["log"].get("setpoint_acceleration")
    for ax, lin, mp, unit in (
        (ax_a, acc_lin[:, joint], acc_mpc[:, joint], "acceleration [rad/s²]"),
        (ax_j, jerk_lin[:, joint], jerk_mpc[:, joint], "jerk [rad/s³]"),
    ):
        rms_lin, rms_mpc = rolling_rms(lin, window), rolling_rms(mp, window)
        ax.plot(t_lin, lin, color="tab:red", lw=0.4, alpha=0.35)
        ax.plot(t_mpc, mp, color="tab:blue", lw=0.4, alpha=0.35)
        ax.plot(t_lin, rms_lin, color="tab:red", lw=1.8, label=f"{labels[0]}, rolling RMS")
        ax.plot(t_mpc, rms_mpc, color="tab:blue", lw=1.8, label=f"{labels[1]}, rolling RMS")
        if ax is ax_a and commanded is not None:
            ax.plot(t_mpc, commanded[:, joint], color="tab:blue", lw=0.9, ls="--",
                    label=f"{labels[1]}, commanded (setpoint)")  # fmt: skip
        top = 1.6 * max(np.percentile(rms_lin, 99), np.percentile(rms_mpc, 99))
        ax.set_ylim(-0.6 * top, top)
        burst = rms_lin > spike_factor * np.mean(rms_lin)
        for start, stop in _spans(burst):
            ax.axvspan(t_lin[start], t_lin[stop - 1], color="0.85", zorder=0)
        ax.set_ylabel(unit)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper left", ncol=3)
    ax_j.set_xlabel(
        f"time [s]   (thin: measured samples; bold: RMS over {window_s:g} s; shaded: the "
        f"{labels[0]} RMS above {spike_factor:g}x its mean)",
        fontsize=8,
    )
    head = f"Acceleration and jerk of {ARM_JOINT_NAMES[joint]} (measured)"
    fig.suptitle(head + (f"\n{title}" if title else ""), fontsize=10)
    fig.tight_layout()
    return _save(fig, plt, path)


def plot_speed_sweep(
    rows: list[dict[str, Any]], path: str | Path, title: str | None = None
) -> Path:
    """Write success and mean |j| against speed, one line per smoother.

    Left: success rate with its Wilson 95 % interval (error bars); right: mean |j| [rad/s³] of
    the measured motion on a log axis. Rows with an MPC joint subset or options are left out
    (they are not the smoother's default).

    Parameters
    ----------
    rows : list of dict
        Table I condition rows (``smoother``, ``speed``, ``success_rate``, ``success_ci95``,
        ``mean_abs_jerk``, ``mpc_joints``, ``options``).
    path : str or Path
        PNG file to write.
    title : str, optional
        Put above both panels.
    """
    plt = _pyplot()
    fig, (ax_success, ax_jerk) = plt.subplots(1, 2, figsize=(11, 4.2))
    plain = [r for r in rows if r.get("mpc_joints") is None and not r.get("options")]
    names = list(dict.fromkeys(r["smoother"] for r in plain))
    for k, smoother in enumerate(names):
        mine = sorted((r for r in plain if r["smoother"] == smoother), key=lambda r: r["speed"])
        nudge = 0.04 * (k - (len(names) - 1) / 2)  # apart, so that the intervals do not overlap
        speeds = [r["speed"] + nudge for r in mine]
        rate = np.array([r["success_rate"] for r in mine])
        low, high = np.array([r["success_ci95"] for r in mine]).T
        ax_success.errorbar(speeds, 100 * rate, yerr=100 * np.vstack([rate - low, high - rate]),
                            marker="o", capsize=3, label=smoother)  # fmt: skip
        ax_jerk.plot(speeds, [r["mean_abs_jerk"] for r in mine], marker="o", label=smoother)
    ax_success.set(xlabel="speed multiplier", ylabel="success [%] (Wilson 95 %)", ylim=(0, 102))
    ax_jerk.set(xlabel="speed multiplier", ylabel="mean |j| [rad/s³]", yscale="log")
    for ax in (ax_success, ax_jerk):
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    if title:
        fig.suptitle(title)
    return _save(fig, plt, path)
