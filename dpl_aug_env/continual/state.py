"""The state file of a continual-learning run, ``state.json``: :class:`ContinualState`.

Its layout is versioned by :data:`STATE_VERSION`. A run started again goes on from it only
with the same settings (:func:`_plan`: the number of rounds and the baselines, the
:data:`EXTENDABLE` settings, may change) and the same demonstrations (:func:`_check_same_demos`).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from dpl_aug_env._jsonio import write_json
from dpl_aug_env._registration import V0_ENV_ID

EXTENDABLE = ("rounds", "baseline", "baseline_rounds")
"""Settings a run may change when it is started again: more rounds, baselines added."""

_WRITTEN_BEFORE = {
    "max_success_drop": None,
    "on_reject": "slower",
    "min_speed": 1.1,
    "governor": None,
    "conv_precision": None,
    "smoother_options": {},
}
"""What a state file written before these settings existed ran with (every round kept)."""


def _plan(settings: Any) -> Any:
    """Return the settings a restarted run must share with the state file's.

    The number of rounds and the baseline may change (a run can be extended); settings a state
    file predates count as the behaviour it was written with (:data:`_WRITTEN_BEFORE`); a
    packaged starting checkpoint is named by its file, wherever the package lies. Where the
    demonstrations lie (``demos_root``) is left out: the run checks the demonstrations
    themselves (:func:`_check_same_demos`).
    """
    if not isinstance(settings, dict) or not isinstance(settings.get("config"), dict):
        return settings
    config = {**_WRITTEN_BEFORE, **settings["config"]}
    from dpl_aug_env.policies.checkpoint import CHECKPOINT_DIR

    initial = settings.get("initial")
    if isinstance(initial, str) and Path(initial).parent.parts[-3:] == CHECKPOINT_DIR.parts[-3:]:
        initial = f"packaged:{Path(initial).name}"  # the same file in another checkout
    return {
        **{k: v for k, v in settings.items() if k != "demos_root"},
        "initial": initial,
        "config": {k: v for k, v in config.items() if k not in EXTENDABLE},
    }


def _check_same_demos(
    state: dict[str, Any], work: Path, demos: Any, episodes: Any, task_time: float
) -> None:
    """Refuse to resume a run whose demonstrations were other ones than those found now.

    The episodes the starting checkpoint names (a list for one dataset, a dict by dataset for
    several) and their mean task time [s] identify them (a state file written before they were
    recorded is not checked).
    """
    before = state.get("demos_episodes", "unrecorded")
    before_time = state.get("demos_task_time_s")
    if before == "unrecorded" or before_time is None:
        return
    same_time = (math.isnan(before_time) and math.isnan(task_time)) or math.isclose(
        before_time, task_time, rel_tol=1e-9
    )
    if before != episodes or not same_time:
        raise ValueError(
            f"{work} was run on other demonstrations of {demos} (episodes {before}, mean task "
            f"time {before_time:.6g} s) than the ones found now (episodes {episodes}, "
            f"{task_time:.6g} s): point --demos-root at the dataset it used, pass --overwrite, "
            "or choose another --out"
        )


STATE_VERSION = 1
"""Version of the state file's layout (:class:`ContinualState`); a file without one is version
1, the layout before it was numbered."""


@dataclass
class ContinualState:
    """What a continual-learning run has finished: its state file, ``state.json``.

    Attributes
    ----------
    settings : dict
        The run's settings (``env_id``, ``config``, ``initial``, ``demos``, ``demos_root``).
    rounds : dict of int to dict
        Finished rounds by number (0: the starting policy); see :func:`run_continual`.
    baselines : dict of int to dict
        Finished baselines by the round they are paired with.
    sped_up : dict or None
        The starting policy at the run's speed by linear interpolation, once evaluated.
    stopped : str or None
        Why the loop ended before its last round.
    demos_task_time_s : float or None
        Mean task time of the demonstrations [s] (None: not recorded yet).
    demos_episodes : list of int, dict of str to (list of int or None), or None
        The demonstrations the starting checkpoint was trained on (None: all of them); for
        demonstrations in several datasets, by dataset id.
    wall_time_s : float
        Wall time of every session of the run so far [s].
    """

    settings: dict[str, Any]
    rounds: dict[int, dict[str, Any]] = field(default_factory=dict)
    baselines: dict[int, dict[str, Any]] = field(default_factory=dict)
    sped_up: dict[str, Any] | None = None
    stopped: str | None = None
    demos_task_time_s: float | None = None
    demos_episodes: list[int] | dict[str, list[int] | None] | None = None
    wall_time_s: float = 0.0

    def to_json(self) -> dict[str, Any]:
        """Return the state file's contents (rows after ``settings.config.rounds`` left out).

        Returns
        -------
        dict
            ``state_version``, ``settings``, ``rounds`` and ``baseline`` (lists of rows in
            round order), ``sped_up``, ``wall_time_s``, ``demos_task_time_s``,
            ``demos_episodes`` and ``stopped``.
        """
        last = self.settings.get("config", {}).get("rounds", math.inf)
        return {
            "state_version": STATE_VERSION,
            "settings": self.settings,
            "rounds": [self.rounds[r] for r in sorted(self.rounds) if r <= last],
            "sped_up": self.sped_up,
            "wall_time_s": self.wall_time_s,
            "demos_task_time_s": self.demos_task_time_s,
            "demos_episodes": self.demos_episodes,
            "stopped": self.stopped,
            "baseline": [self.baselines[r] for r in sorted(self.baselines) if r <= last],
        }

    @classmethod
    def from_json(cls, data: Any, path: str | Path = "the state") -> ContinualState:
        """Read a state file's contents (any version up to :data:`STATE_VERSION`).

        A file written before the env id was recorded ran on v0.

        Raises
        ------
        ValueError
            If ``data`` is not a state of a known version (the message names ``path``).
        """

        def corrupt(problem: str) -> ValueError:
            return ValueError(
                f"{path} is not a continual-learning state file ({problem}); remove it or pass "
                "overwrite=True (--overwrite) to start again"
            )

        if not isinstance(data, dict):
            return_type = type(data).__name__
            raise corrupt(f"it holds a {return_type}, not an object")
        version = data.get("state_version", 1)
        if version not in range(1, STATE_VERSION + 1):
            raise corrupt(
                f"state_version {version!r}; this package reads versions 1 to {STATE_VERSION}"
            )
        missing = [key for key in ("settings", "rounds") if key not in data]
        if missing or not isinstance(data["settings"], dict):
            raise corrupt(f"no {' or '.join(missing) or 'settings object'}")
        rows = {"rounds": data["rounds"], "baseline": data.get("baseline") or []}
        for key, value in rows.items():
            if not isinstance(value, list) or not all(
                isinstance(row, dict) and isinstance(row.get("round"), int) for row in value
            ):
                raise corrupt(f"{key} is not a list of rows numbered by 'round'")
        settings = {**data["settings"]}
        settings.setdefault("env_id", V0_ENV_ID)  # written before the env id
        return cls(
            settings=settings,
            rounds={row["round"]: row for row in rows["rounds"]},
            baselines={row["round"]: row for row in rows["baseline"]},
            sped_up=data.get("sped_up"),
            stopped=data.get("stopped"),
            demos_task_time_s=data.get("demos_task_time_s"),
            demos_episodes=data.get("demos_episodes"),
            wall_time_s=float(data.get("wall_time_s", 0.0)),
        )

    @classmethod
    def load(cls, path: str | Path) -> ContinualState | None:
        """Read ``path`` (None if there is no such file).

        Raises
        ------
        ValueError
            If the file is not readable JSON or not a state file.
        """
        path = Path(path)
        if not path.exists():
            return None
        try:
            data = json.loads(path.read_text())
        except json.JSONDecodeError as error:
            raise ValueError(
                f"{path} is not readable JSON ({error}); remove it or pass overwrite=True "
                "(--overwrite) to start again"
            ) from error
        return cls.from_json(data, path)

    def save(
        self, path: str | Path, *, env_id: str | None = None, checkpoint: str | Path | None = None
    ) -> None:
        """Write :meth:`to_json` to ``path``, stamped with its provenance (env id, checkpoint)."""
        write_json(path, self.to_json(), env_id=env_id, checkpoint=checkpoint)
