"""The rounds of a continual-learning run as text: :func:`format_continual` (a Markdown table).

:func:`_round_line` is the one-line summary the loop logs after each evaluation.
"""

from __future__ import annotations

import math
from typing import Any

from dpl_aug_env.stats import format_rate


def _round_line(row: dict[str, Any], label: str | None = None) -> str:
    return (
        f"{label or 'round ' + str(row['round'])}: success {row['success_rate']:.0%}, task time "
        f"{_fmt(row['mean_task_time_s'], '.2f')} s, "
        f"speed-up {_fmt(row['speedup_vs_demos'], '.2f')}x, "
        f"mean |a| {_fmt(row['mean_abs_acc'], '.3f')}, "
        f"mean |j| {_fmt(row['mean_abs_jerk'], '.2f')}"
    )


def _fmt(value: Any, spec: str) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "n/a"
    return format(value, spec)


def format_continual(result: dict[str, Any]) -> str:
    """Return the rounds as a Markdown table (round 0 is the starting policy; all at 1x).

    Success carries its Wilson 95 % interval; rounds >= 1 name their augmentation speed and
    whether they were kept; baseline rows (the starting policy fine-tuned on downsampled
    demonstrations) follow their round, with the paired McNemar p of round against baseline.
    """
    lines = [
        "| round | augmented at | kept | success | task time [s] | speed-up vs demos "
        "| mean abs vel [rad/s] | mean abs acc [rad/s^2] | mean abs jerk [rad/s^3] |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    rows = list(result["rounds"])
    sped_up = result.get("sped_up")
    baselines = {row["round"]: row for row in result.get("baseline") or []}

    def line(label: str, speed: str, kept: str, row: dict[str, Any]) -> str:
        rate, interval = row["success_rate"], row.get("success_ci95")
        success = "n/a" if rate is None else format_rate(rate, interval)
        return (
            f"| {label} | {speed} | {kept} | {success} "
            f"| {_fmt(row['mean_task_time_s'], '.2f')} | {_fmt(row['speedup_vs_demos'], '.2f')}x "
            f"| {_fmt(row['mean_abs_vel'], '.3f')} | {_fmt(row['mean_abs_acc'], '.3f')} "
            f"| {_fmt(row['mean_abs_jerk'], '.2f')} |"
        )

    config = result["settings"]["config"]
    for row in rows:
        if row["round"] == 0:
            lines.append(line("0", "", "", row))
            continue
        kept = "yes" if row.get("accepted", True) else "no"
        speed = f"{row.get('speed', config['speed']):g}x {config['smoother']}"
        if config.get("governor") is not None:
            speed += f", governed (ran at {row['achieved_speed']:.2f}x)"
        lines.append(line(str(row["round"]), speed, kept, row))
        baseline = baselines.get(row["round"])
        if baseline is not None:
            test = baseline.get("round_vs_baseline", {}).get("success_test", {})
            p_value = f", p = {test['p_value']:.2g}" if "p_value" in test else ""
            label = f"baseline {row['round']}: demos every {baseline['factor']:g}{p_value}"
            lines.append(line(label, "", "", baseline))
    if sped_up is not None:
        lines.append(line(f"0 at {sped_up['speed']:g}x, linear", "", "", sped_up))
    demos = result.get("demos_task_time_s")
    lines.append("")
    lines.append(
        f"Demonstrations' mean task time: {_fmt(demos, '.2f')} s. Rounds >= 1: fine-tuned on "
        f"{config['smoother']} rollouts of the last kept round's policy at the speed named, "
        "evaluated at 1x."
    )
    if result.get("stopped"):
        lines.append(f"Stopped: {result['stopped']}.")
    return "\n".join(lines)
