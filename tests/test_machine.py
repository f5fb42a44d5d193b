"""The record of the CPU and the numerical kernels a run used."""

import json
import os
import subprocess
import sys

import pytest

from dpl_aug_env.machine import KERNEL_PINS, cpu_kernels

SCRIPT = (
    "import json, torch\n"
    "from dpl_aug_env.machine import cpu_kernels\n"
    "print(json.dumps(cpu_kernels()))"
)


def _kernels_in_a_fresh_process(**env: str) -> dict:
    base = {k: v for k, v in os.environ.items() if k not in KERNEL_PINS}
    out = subprocess.run(
        [sys.executable, "-c", SCRIPT], env={**base, **env}, capture_output=True, text=True,
        check=True,
    )  # fmt: skip
    return json.loads(out.stdout)


@pytest.mark.parametrize(("setting", "dispatched"), [("default", "DEFAULT"), ("avx2", "AVX2")])
def test_the_record_names_the_kernels_pytorch_dispatches_to(setting, dispatched):
    record = _kernels_in_a_fresh_process(ATEN_CPU_CAPABILITY=setting)
    assert record["torch_cpu_capability"] == dispatched
    assert record["pins"]["ATEN_CPU_CAPABILITY"] == setting
    assert record["pins"]["MKL_CBWR"] is None


def test_the_suite_runs_with_every_pin_and_records_them():
    record = cpu_kernels()
    assert record["pins"] == KERNEL_PINS
    assert record["cpu"]


def test_evaluate_records_its_kernels():
    from dpl_aug_env.evaluation import evaluate

    payload = evaluate("expert", episodes=1, max_steps=2, progress=False).to_json()
    assert payload["kernels"]["pins"] == KERNEL_PINS
    assert list(payload)[-1] == "per_episode"
