"""Env checkers whose warnings fail the test.

Gymnasium's ``check_env`` reports most faults through ``gymnasium.logger.warn`` and
Stable-Baselines3's ``check_env(..., warn=True)`` through ``warnings.warn``; pytest's
``filterwarnings`` setting turns only the package's own warnings into errors, so a bare call
passes whatever the checker finds. :func:`check_env_strictly` records every warning the checker
emits and fails on any that is not accepted on purpose, each with its reason.
"""

from __future__ import annotations

import re
import warnings
from collections.abc import Callable, Mapping
from typing import Any

ACCEPTED: Mapping[str, str] = {}
"""Warnings every check accepts: regular expression -> reason (none)."""

JOINT_TARGET_ACTIONS: Mapping[str, str] = {
    r"symmetric and normalized (Box action )?space": (
        "the garment envs' action is absolute joint targets [rad] and the gripper opening [m], "
        "the units of the imitation data, by design; RL agents get dpl_aug_env.rl.normalized, "
        "which rescales it to [-1, 1] and is checked without this exception"
    ),
}
"""Accepted for the garment envs' own action space (not for their normalized wrappers)."""


def check_env_strictly(
    check: Callable[..., Any],
    env: Any,
    accepted: Mapping[str, str] | None = None,
    **kwargs: Any,
) -> list[str]:
    """Run ``check(env, **kwargs)`` and fail on any warning not in ``accepted`` or :data:`ACCEPTED`.

    Parameters
    ----------
    check : callable
        ``gymnasium.utils.env_checker.check_env`` or SB3's ``check_env``.
    env : gymnasium.Env
        The env checked.
    accepted : mapping of str to str, optional
        Regular expression of an accepted warning -> why it is accepted here.
    **kwargs
        Passed to ``check``.

    Returns
    -------
    list of str
        The accepted warnings that were emitted (so a test can assert they still occur).
    """
    allow = {**ACCEPTED, **(accepted or {})}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check(env, **kwargs)
    messages = [f"{w.category.__name__}: {w.message}" for w in caught]
    unexpected = [m for m in messages if not any(re.search(p, m) for p in allow)]
    assert not unexpected, "the env checker warned:\n" + "\n".join(unexpected)
    return [m for m in messages if m not in unexpected]
