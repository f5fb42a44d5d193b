"""Continual learning on MPC-augmented data: rounds that make the imitation policy natively fast.

One round (:func:`run_continual`):

1. **Augment.** The last kept SARNN runs at the round's speed through
   :class:`~dpl_aug_env.wrappers.SpeedSmoothingWrapper` with the smoother (MPC: its reference is
   the policy's recursive prediction over ``preview`` waypoints); the successful episodes are
   recorded, resampled to the 10 Hz policy period (:func:`dpl_aug_env.data.collect`). Each round
   rolls out on its own seeds, disjoint from the evaluation seeds.
2. **Fine-tune.** That checkpoint is trained further, by its own recorded recipe, on the round's
   episodes (``data="new"``), or on the demonstrations plus every kept round's episodes so far
   (``data="all"``), with a held-out split by episode and the best weights kept.
3. **Evaluate natively.** The new policy runs at 1x, by linear interpolation (the env's own
   timing), on the evaluation seeds; success, task time and the motion's mean |v|, |a|, |j| are
   measured by the Table I protocol (:func:`dpl_aug_env.table1.run_condition`: the measured joints
   at 5 ms, from the start to the step that succeeds).
4. **Keep or not.** A round whose success is more than ``max_success_drop`` below round 0's is
   not kept: the next round starts again from the last kept checkpoint, slower
   (:func:`plan_next_round`).

With ``baseline``, the kept rounds (or those of ``baseline_rounds``) are each paired with the
simpler alternative on the same seeds: the starting checkpoint fine-tuned on the demonstrations
downsampled by the round's target speed-up. The baselines run once the rounds are done, the
last round's first, so that a run cut short has its furthest comparison.

Round 0 is the starting policy evaluated the same way. ``speedup_vs_demos`` is the mean task time
of the demonstrations over the round's mean task time. With ``compare_sped_up`` the starting
policy is also run at ``speed`` x by linear interpolation on the evaluation seeds: the sped-up
motion that the natively fast policy should beat in smoothness.

Everything a run produces lives in its work directory (datasets, the downsampled demonstrations
of the baseline, one checkpoint per round and per baseline, the state file); a stopped run
started again with the same settings goes on from the last finished step: collections resume
by themselves, finished fine-tunes and evaluations are reused.

The loop is :class:`ContinualLearning`, one method per step: collect a round, fine-tune,
evaluate and keep the round or not, run a baseline
(:meth:`ContinualLearning.collect_round`, :meth:`ContinualLearning.fine_tune_round`,
:meth:`ContinualLearning.evaluate_round`, :meth:`ContinualLearning.run_baseline`); the state
file is a :class:`ContinualState`, versioned by :data:`STATE_VERSION`.

The package has one module per concept: :mod:`.config` (:class:`ContinualConfig` and its
choices), :mod:`.rounds` (a round's datasets, evaluation, row, keeping and the next round's
plan, :func:`compare_rounds`), :mod:`.state` (the state file), :mod:`.loop` (the loop) and
:mod:`.report` (:func:`format_continual`); every name is importable from here.
"""

from dpl_aug_env.continual.config import (
    DATA_MODES,
    EPISODE_METRICS,
    REJECT_MODES,
    ROUND_KEYS,
    ContinualConfig,
)
from dpl_aug_env.continual.loop import (
    ContinualLearning,
    Source,
    run_continual,
)
from dpl_aug_env.continual.loop import _compare_or_none as _compare_or_none
from dpl_aug_env.continual.loop import _fine_tune_recipe as _fine_tune_recipe
from dpl_aug_env.continual.report import _fmt as _fmt
from dpl_aug_env.continual.report import _round_line as _round_line
from dpl_aug_env.continual.report import format_continual
from dpl_aug_env.continual.rounds import (
    RoundPlan,
    baseline_dataset_id,
    compare_rounds,
    demos_task_time,
    evaluate_at_speed,
    plan_next_round,
    round_dataset_id,
    round_kept,
    trained_demos,
    trained_episode_ids,
)
from dpl_aug_env.continual.rounds import _round_row as _round_row
from dpl_aug_env.continual.state import _WRITTEN_BEFORE as _WRITTEN_BEFORE
from dpl_aug_env.continual.state import (
    EXTENDABLE,
    STATE_VERSION,
    ContinualState,
)
from dpl_aug_env.continual.state import _check_same_demos as _check_same_demos
from dpl_aug_env.continual.state import _plan as _plan

# In the order the names were defined in (the API page follows it: members_order "__all__").
__all__ = [  # noqa: RUF022
    "DATA_MODES",
    "EPISODE_METRICS",
    "REJECT_MODES",
    "ROUND_KEYS",
    "ContinualConfig",
    "round_dataset_id",
    "baseline_dataset_id",
    "trained_demos",
    "demos_task_time",
    "trained_episode_ids",
    "evaluate_at_speed",
    "round_kept",
    "RoundPlan",
    "plan_next_round",
    "compare_rounds",
    "EXTENDABLE",
    "STATE_VERSION",
    "Source",
    "ContinualState",
    "ContinualLearning",
    "run_continual",
    "format_continual",
]
