"""The TorchRL task envs: specs, keys, shapes, dtypes, budgets."""

from __future__ import annotations

import torch
from torchrl.envs.utils import check_env_specs

from tests.conftest import TEST_IMAGE_SIZE
from worlddp.envs import TASKS, keys, make_env


def expected_keys(task: str) -> dict:
    spec = TASKS[task]
    n_ent, n_obj, size = len(spec.entities), len(spec.objects), TEST_IMAGE_SIZE
    n_cubes = 3 if task == "cube-triple" else 1
    nq, nv = {"cube-single": (21, 20), "cube-triple": (35, 32)}.get(task, (25, 24))
    out = {
        keys.PIXELS: ((3, size, size), torch.uint8),
        keys.GOAL_PIXELS: ((3, size, size), torch.uint8),
        keys.ENTITY_MASKS: ((n_ent, size, size), torch.bool),
        keys.CONTACT: ((n_obj,), torch.bool),
        keys.SUCCESS: ((1,), torch.bool),
        keys.SUCCESS_OGBENCH: ((1,), torch.bool),
        keys.CUBES_PLACED: ((1,), torch.int64),
        keys.BUTTONS_MATCH: ((1,), torch.bool),
        keys.EE_POS: ((3,), torch.float32),
        keys.EE_YAW: ((1,), torch.float32),
        keys.EE_VEL: ((3,), torch.float32),
        keys.GRIPPER_STATE: ((1,), torch.float32),
        keys.EPISODE_INDEX: ((1,), torch.int64),
        keys.QPOS: ((nq,), torch.float32),
        keys.QVEL: ((nv,), torch.float32),
        keys.CUBE_POS: ((n_cubes, 3), torch.float32),
        keys.GOAL_CUBE_POS: ((n_cubes, 3), torch.float32),
    }
    if spec.is_scene:
        for key in (keys.BUTTON_STATES, keys.GOAL_BUTTON_STATES):
            out[key] = ((2,), torch.int64)
        for key in (keys.DRAWER_POS, keys.GOAL_DRAWER_POS, keys.WINDOW_POS, keys.GOAL_WINDOW_POS):
            out[key] = ((1,), torch.float32)
    return out


def test_check_env_specs(task_env):
    _, env = task_env
    check_env_specs(env)


def test_rollout_has_every_key_with_its_shape_and_dtype(task_env):
    task, env = task_env
    rollout = env.rollout(20, break_when_any_done=False)
    assert rollout.batch_size == (20,)
    for key, (shape, dtype) in expected_keys(task).items():
        for where in (key, ("next", *((key,) if isinstance(key, str) else key))):
            value = rollout.get(where)
            assert value.shape == (20, *shape), (where, value.shape)
            assert value.dtype == dtype, (where, value.dtype)
    masks = rollout[keys.ENTITY_MASKS]
    assert (masks.sum(1) == 1).all(), "every pixel belongs to exactly one entity"
    assert rollout["action"].abs().max() <= 1
    # the arm moves under random actions, the goal image stays
    assert not torch.equal(rollout[keys.EE_POS][0], rollout["next", keys.EE_POS][-1])
    assert (rollout[keys.GOAL_PIXELS] == rollout[keys.GOAL_PIXELS][0]).all()
    assert (rollout["next", "step_count"].squeeze(-1) == torch.arange(1, 21)).all()


def test_each_task_has_the_papers_budget(task_env):
    task, env = task_env
    assert [TASKS[t].budget for t in TASKS] == [200, 600, 200, 400]
    assert env.transform[1].max_steps == TASKS[task].budget


def test_budget_override_truncates_the_episode():
    env = make_env("cube-single", image_size=TEST_IMAGE_SIZE, look="fast", budget=3, render_masks=False, seed=0)
    rollout = env.rollout(10)  # stops at the first done
    assert rollout.batch_size == (3,)
    assert rollout["next", "truncated"].squeeze(-1).tolist() == [False, False, True]
    assert not rollout["next", keys.ENTITY_MASKS].any(), "render_masks=False leaves the masks empty"
    env.close()


def test_privileged_state_matches_the_simulator(task_env):
    _, env = task_env
    td = env.reset()
    sim = env.base_env._env.sim
    assert torch.allclose(td[keys.QPOS], torch.as_tensor(sim.data.qpos, dtype=torch.float32))
    obj = sim.object_state()
    assert torch.allclose(td[keys.CUBE_POS], torch.as_tensor(obj.cube_pos, dtype=torch.float32))
    assert not td[keys.SUCCESS].item(), "no episode starts solved"
