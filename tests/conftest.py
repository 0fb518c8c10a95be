"""Shared fixtures: one small env per task for the whole session (building one costs a few seconds)."""

from __future__ import annotations

import pytest
import torch

import worlddp  # noqa: F401  (MUJOCO_GL before mujoco)
from worlddp.envs import TASKS, make_env

torch.set_num_threads(1)

TEST_IMAGE_SIZE = 64


@pytest.fixture(scope="session", params=list(TASKS))
def task_env(request):
    """(task name, TorchRL env at 64 px, fast look, seeded)."""
    env = make_env(request.param, image_size=TEST_IMAGE_SIZE, look="fast", seed=0)
    yield request.param, env
    env.close()
