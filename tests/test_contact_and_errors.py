"""Per-object gripper contact from MuJoCo contacts, and the errors bad input gets."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from tests.conftest import TEST_IMAGE_SIZE
from worlddp.envs import OGBenchTask, generate_suite, get_task, make_env


def cube_yaw(sim, cube: int) -> float:
    w, x, y, z = sim.data.joint(f"object_joint_{cube}").qpos[3:]
    return float(np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))


def move_to(sim, target, yaw, gripper, steps):
    """Proportional end-effector control towards ``target`` with the fingers square to ``yaw``;
    returns the contacts seen at each step."""
    seen = []
    for _ in range(steps):
        proprio = sim.proprio()
        delta = (np.asarray(target) - proprio["ee_pos"]) / 0.01
        turn = (yaw - proprio["ee_yaw"][0] + np.pi / 4) % (np.pi / 2) - np.pi / 4  # a cube is square
        sim.step(np.concatenate([np.clip(delta, -1, 1), [np.clip(turn / 0.3, -1, 1), gripper]]))
        seen.append(sim.contacts().copy())
    return np.array(seen)


@pytest.mark.parametrize("task", ["cube-single", "cube-triple"])
def test_grasping_a_cube_is_labelled_as_contact_with_that_cube_only(task):
    spec = get_task(task)
    sim = spec.make_simulator(image_size=TEST_IMAGE_SIZE, look="fast")
    for cube in range(sim.num_cubes):
        sim.set_state(generate_suite(task, 1, seed=0).episodes[0].start)
        assert not sim.contacts().any(), "the arm starts in the air"
        above = sim.object_state().cube_pos[cube] + [0, 0, 0.10]
        yaw = cube_yaw(sim, cube)
        centre = above - [0, 0, 0.10]
        approach = np.concatenate([move_to(sim, above, yaw, -1.0, 40), move_to(sim, centre, yaw, -1.0, 30)])  # open
        grasp = move_to(sim, centre, yaw, 1.0, 15)  # close
        assert not approach.any(), "open fingers straddle the cube without touching it"
        assert grasp[-5:, cube].all(), f"closed fingers touch cube {cube}"
        assert sim.proprio()["gripper_state"][0] < 0.9, "the cube keeps the fingers from closing fully"
        assert not np.delete(grasp, cube, axis=1).any(), "no other cube is touched"
    sim.close()


def test_unknown_task_lists_the_known_ones():
    with pytest.raises(ValueError, match="unknown task 'cube-quadruple'; known tasks: cube-single, cube-triple"):
        make_env("cube-quadruple")


@pytest.mark.parametrize("size", [8, 4096, 64.0, "64"])
def test_image_size_the_renderer_refuses_is_named(size):
    with pytest.raises(ValueError, match=f"image_size={size!r}"):
        OGBenchTask("cube-single", image_size=size)


def test_unknown_look_is_named():
    with pytest.raises(ValueError, match="look='pretty' is not one of"):
        OGBenchTask("cube-single", image_size=TEST_IMAGE_SIZE, look="pretty")


def run_python(code: str, **env) -> subprocess.CompletedProcess:
    clean = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}
    return subprocess.run(
        [sys.executable, "-c", code], env={**clean, **env}, capture_output=True, text=True, timeout=120
    )


def test_package_selects_egl_unless_the_user_chose():
    code = "import os, worlddp, mujoco; print(os.environ['MUJOCO_GL'])"
    assert run_python(code).stdout.strip() == "egl"
    assert run_python(code, MUJOCO_GL="osmesa").stdout.strip() == "osmesa"


def test_missing_opengl_backend_fails_with_one_message_that_says_what_to_install():
    # PyOpenGL pinned to another platform makes the EGL backend unloadable, as a missing libEGL does;
    # dm_control (under OGBench's env classes) loads the backend when the first env is built.
    code = "from worlddp.envs import OGBenchTask\nOGBenchTask('cube-single', image_size=64)"
    result = run_python(code, MUJOCO_GL="egl", PYOPENGL_PLATFORM="osmesa")
    assert result.returncode != 0
    last_line = result.stderr.strip().splitlines()[-1]
    assert last_line.startswith("worlddp.envs.simulator.RenderBackendError: MuJoCo could not create an OpenGL context")
    assert "apt-get install libegl1" in result.stderr
