r"""Train PPO and SAC on ``dpl_aug_env/GarmentReachGrasp-v0`` with and without MPC on the actions.

For each run (algorithm x smoother during training) the script trains within a wall-clock budget
(resuming a run whose ``runs/rl/<name>/last.zip`` exists; a finished run is skipped), then
evaluates the trained agent and a random policy on the same held-out seeds, each executed through
``SpeedSmoothingWrapper`` with linear interpolation (the env's own execution, "without MPC") and
with the MPC, and reports Table I's figures: success rate, mean |velocity|, |acceleration|,
|jerk| of the measured joint angles at 5 ms. It writes ``results/rl/rl_study.json`` and
``results/rl/rl_learning_curves.png``.

Run (one training process at a time; ``torch.set_num_threads(1)`` inside)::

    MUJOCO_GL=egl .venv/bin/python examples/train_sb3.py --runs ppo:none ppo:mpc \
        --budget-min 12 --episodes 30

or the same through the CLI: ``dpl-aug rl study --runs ppo:none ppo:mpc``.
"""

from __future__ import annotations

import sys

import dpl_aug_env  # noqa: F401  (import before mujoco; registers the ids)
from dpl_aug_env.cli import main

if __name__ == "__main__":
    sys.exit(main(["rl", "study", *sys.argv[1:]]))
