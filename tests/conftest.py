"""Shared fixtures: environments are costly to build, so tests share a few."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import pytest

import dpl_aug_env  # noqa: F401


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
