"""The wrist camera: present in every task, it sees (depth and entity labels) a cube placed under the
gripper, and not one moved out of reach."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from worlddp.envs import TASKS, get_task
from worlddp.envs.wrist import WRIST_CAMERA, WRIST_SIZE, focal_length

CUBE_ENTITY = 2  # the first object of every task is a cube


def _place_first_cube(sim, xy) -> None:
    sim.data.joint("object_joint_0").qpos[:3] = [*xy, 0.02]
    mujoco.mj_forward(sim.model, sim.data)


@pytest.mark.parametrize("task", list(TASKS))
def test_the_wrist_camera_sees_a_cube_placed_under_the_gripper(task):
    sim = get_task(task).make_simulator(64, "fast")
    assert WRIST_CAMERA in [sim.model.camera(i).name for i in range(sim.model.ncam)]
    pinch = sim.data.site_xpos[sim._env._pinch_site_id].copy()
    _place_first_cube(sim, pinch[:2])
    depth, labels = sim.render_wrist()
    assert depth.shape == labels.shape == (WRIST_SIZE, WRIST_SIZE) and depth.dtype == np.float32
    seen = labels == CUBE_ENTITY
    assert seen.sum() >= 4, "the cube under the gripper is in view"
    height = pinch[2] - 0.04  # the pinch point above the cube's top face
    assert 0.5 * height < float(np.median(depth[seen])) < 2.0 * height, "its depth is the distance down to it"
    _place_first_cube(sim, pinch[:2] + np.array([0.0, 0.4]))
    assert not (sim.render_wrist()[1] == CUBE_ENTITY).any(), "a cube 40 cm aside is out of view"
    sim.close()


def test_the_wrist_intrinsics_follow_the_field_of_view():
    assert focal_length(32) == pytest.approx(16 / np.tan(np.radians(30)))
