"""Shared fixtures: environments are costly to build, so tests share a few."""

import os

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")
# The values the tests compare against were recorded with these CPU kernels. OpenBLAS, MKL (the
# BLAS of PyTorch's CPU build), PyTorch's own kernels and oneDNN pick their code by CPU at load
# time, and an MPC or SARNN episode turns a last-digit difference into another trajectory; pinned,
# the recorded MPC episodes hold on the Intel Xeon and the AMD EPYC tried (a closed-loop SARNN
# episode does not; its open-loop joint targets are checked to 1e-4: tests/test_rollout.py).
# They take effect only if numpy and torch are not loaded yet (``scripts/test`` exports them
# before Python starts).
for _name, _value in (
    ("OPENBLAS_CORETYPE", "Haswell"),
    ("MKL_CBWR", "AVX2"),
    ("ATEN_CPU_CAPABILITY", "avx2"),
    ("ONEDNN_MAX_CPU_ISA", "AVX2"),
):
    os.environ.setdefault(_name, _value)

import dpl_aug_env  # noqa: E402, F401  (after the settings above)


@pytest.fixture(scope="module")
def state_env():
    """Provide a ``GarmentPickPlaceEnv`` without camera (``obs_mode="state"``)."""
    from dpl_aug_env.envs import GarmentPickPlaceEnv

    env = GarmentPickPlaceEnv(obs_mode="state")
    yield env
    env.close()


@pytest.fixture(scope="module")
def pixel_env():
    """Provide a ``GarmentPickPlaceEnv`` with the head camera (``obs_mode="pixels"``)."""
    from dpl_aug_env.envs import GarmentPickPlaceEnv

    env = GarmentPickPlaceEnv(obs_mode="pixels")
    yield env
    env.close()


@pytest.fixture
def restore_torch_threads():
    """Put torch's thread count back after a test that trains (training sets it)."""
    import torch

    previous = torch.get_num_threads()
    yield
    torch.set_num_threads(previous)
