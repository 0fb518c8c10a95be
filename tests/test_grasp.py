"""The wrist-camera grasp correction: on a constructed state with the gripper a known few millimetres off
a cube, it looks, moves the gripper towards the cube's centre within its bounds and lets the closing go
on; with the gripper high over the cube it lowers it to the grasp height so that the fingers close on the
cube; it finishes a correction it began though the policy stops closing; it does nothing when no object
is in reach or when the policy does not close; under ``env.rollout``
the wrist camera renders only at the steps it asks for. The grasp diagnostics count attempts, corrections
and held grasps."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModuleBase
from torchrl.envs.utils import step_mdp

from worlddp.envs import keys, make_env
from worlddp.envs.simulator import TRANSLATION_PER_UNIT
from worlddp.eval.grasps import correction_picture, correction_steps, grasp_diagnostics, summarise_grasps
from worlddp.policy.grasp import (
    CORRECTED,
    NOTHING_IN_REACH,
    OFFSET,
    GraspCorrected,
    GraspCorrection,
    GraspCorrectionConfig,
    graspable_entities,
)

CFG = GraspCorrectionConfig()
CLOSE = torch.tensor([0.0, 0.0, 0.0, 0.0, 1.0])


def _lowered_sim(env, offset_xy, height=0.025):
    """The env's simulator with the arm moved down until its pinch point is ``height`` over the table, the
    gripper open, and the cube on the table with its centre ``offset_xy`` from the pinch point."""
    sim = env.base_env._env.sim
    for _ in range(40):
        pinch = sim.data.site_xpos[sim._env._pinch_site_id].copy()
        if pinch[2] <= height + 0.002:
            break
        sim.step(np.array([0.0, 0.0, max(-1.0, (height - pinch[2]) / TRANSLATION_PER_UNIT), 0.0, -1.0]))
    cube = pinch[:2] + np.asarray(offset_xy)
    sim.data.joint("object_joint_0").qpos[:] = [*cube, 0.02, 1.0, 0.0, 0.0, 0.0]
    sim.data.qvel[:] = 0.0
    mujoco.mj_forward(sim.model, sim.data)
    return sim, cube


def _observed(env, td):
    """Re-observe the constructed state: one step of a zero action (the env's own observation path)."""
    td = td.set("action", torch.zeros(5))
    return step_mdp(env.step(td))


class Closer(TensorDictModuleBase):
    """A stand-in for the diffusion policy: always commands closing the gripper, no motion."""

    in_keys, out_keys = [], ["action"]

    def forward(self, tensordict):
        return tensordict.set("action", CLOSE.clone())

    def primer(self):
        from torchrl.envs import Compose

        return Compose()


def _corrected_env(task="cube-single"):
    correction = GraspCorrection(graspable_entities(task), CFG)
    policy = GraspCorrected(Closer(), correction)
    env = make_env(task, image_size=64, look="fast", seed=0, render=False)
    env.append_transform(policy.env_transform())
    return env, policy


def test_the_correction_moves_an_offset_gripper_to_the_cube_centre_within_its_bounds():
    env, policy = _corrected_env()
    td = env.reset()
    offset = np.array([0.012, -0.008])  # the cube's centre, from the pinch point
    sim, cube = _lowered_sim(env, offset)
    td = _observed(env, td)
    before = td[keys.EE_POS][:2].numpy()
    rollout = env.rollout(12, policy, auto_reset=False, tensordict=td, break_when_any_done=False)
    actions = rollout["action"]
    assert bool(rollout[keys.WRIST_REQUEST][0]) and actions[0].abs().sum() == 0, "first it holds still and looks"
    moves = rollout[CORRECTED].squeeze(-1)
    assert moves.any(), "then it moves"
    step = actions[moves][:, :2].norm(dim=-1) * TRANSLATION_PER_UNIT
    assert (step <= CFG.max_step + 1e-6).all(), "each corrective move is bounded"
    assert not rollout[NOTHING_IN_REACH].any()
    first = int(moves.nonzero()[0])
    true_offset = cube - rollout[first][keys.EE_POS][:2].numpy()  # the arm settles a little after the drop
    estimate = rollout[first][OFFSET][:2].numpy()
    assert np.linalg.norm(estimate - true_offset) < 0.001, "the wrist view places the cube's centre to 1 mm"
    assert (actions[moves][:, 3:].abs() < 1e-6).all() and (actions[moves][:, 2] <= 0).all(), (
        "moves towards the cube (never up), yaw and gripper held"
    )
    assert int(moves.sum()) + 1 <= CFG.max_steps, "a correction takes at most max_steps steps"
    after = rollout[-1]["next", keys.EE_POS][:2].numpy()
    assert np.linalg.norm(after - cube) < 0.5 * np.linalg.norm(before - cube), "the gripper moved to the cube"
    assert np.linalg.norm(after - before) <= CFG.max_steps * CFG.max_step + 0.005, "within its distance bound"
    assert rollout[-1]["next", keys.GRIPPER_STATE].item() > 0.2, "and the closing went on"
    seen = rollout["next", keys.WRIST_SEEN].squeeze(-1)
    assert torch.equal(seen, rollout[keys.WRIST_REQUEST].squeeze(-1)), "the camera rendered when asked, only"
    assert correction_steps(rollout) == (first, int(moves.nonzero()[-1]))
    picture = correction_picture(rollout, "cube-single", image_size=64)
    assert picture.size[0] > 3 * 160 and picture.getextrema()[0][1] > 0, "main and wrist camera, before and after"
    env.close()


def test_a_gripper_high_over_the_cube_is_lowered_to_the_grasp_height_and_closes_on_the_cube():
    env, policy = _corrected_env()
    td = env.reset()
    sim, cube = _lowered_sim(env, np.array([0.012, -0.008]), height=0.065)  # 4.5 cm over the cube's centre
    td = _observed(env, td)
    rollout = env.rollout(16, policy, auto_reset=False, tensordict=td, break_when_any_done=False)
    moves = rollout[CORRECTED].squeeze(-1)
    first, last = int(moves.nonzero()[0]), int(moves.nonzero()[-1])
    descent = -float(rollout[first][OFFSET][2])
    true_descent = float(rollout[first][keys.EE_POS][2]) - 0.02  # the cube's centre: 2 cm over the table
    assert abs(descent - true_descent) < 0.002, "the wrist view gives the descent to the grasp height to 2 mm"
    dz = -rollout["action"][moves][:, 2] * TRANSLATION_PER_UNIT
    assert (dz > 0).all() and (dz <= CFG.max_step + 1e-6).all(), "bounded moves down, never up"
    assert int(moves.sum()) + 1 <= CFG.max_steps
    settled = rollout[last]["next"]
    assert float(settled[keys.EE_POS][2]) - 0.02 <= CFG.height_tolerance + 0.003, "lowered to the grasp height"
    assert np.linalg.norm(settled[keys.EE_POS][:2].numpy() - cube) < 0.005, "and over the cube's centre"
    assert rollout[-1]["next", keys.GRIPPER_STATE].item() > 0.2
    assert _lift(sim) >= 0.02, "the fingers closed on the cube: it rises with them"
    env.close()


def _lift(sim, steps=15) -> float:
    """Close the gripper fully, lift it, and return how far the cube rose (metres)."""
    start = float(sim.data.joint("object_joint_0").qpos[2])
    for action in [[0.0, 0.0, 0.0, 0.0, 1.0]] * 8 + [[0.0, 0.0, 0.5, 0.0, 1.0]] * steps:
        sim.step(np.array(action))
    return float(sim.data.joint("object_joint_0").qpos[2]) - start


def test_closing_high_over_the_cube_without_the_correction_lifts_nothing():
    """The failure the height correction removes: the same state, closed and lifted where the policy closed."""
    env = make_env("cube-single", image_size=64, look="fast", seed=0, render=False)
    env.reset()
    sim, _ = _lowered_sim(env, np.array([0.012, -0.008]), height=0.065)
    assert _lift(sim) < 0.005
    env.close()


class CloseOnceThenLeave(TensorDictModuleBase):
    """A policy whose chunk moved on while the correction held it back: it commands closing once, then
    moving away with the gripper open."""

    in_keys, out_keys = [], ["action"]

    def __init__(self):
        super().__init__()
        self.calls = 0

    def forward(self, tensordict):
        self.calls += 1
        leave = torch.tensor([0.5, 0.0, 0.5, 0.0, -1.0])
        return tensordict.set("action", CLOSE.clone() if self.calls == 1 else leave)

    def primer(self):
        from torchrl.envs import Compose

        return Compose()


def test_a_correction_under_way_finishes_and_closes_though_the_policy_stops_closing():
    correction = GraspCorrection(graspable_entities("cube-single"), CFG)
    policy = GraspCorrected(CloseOnceThenLeave(), correction)
    env = make_env("cube-single", image_size=64, look="fast", seed=0, render=False)
    env.append_transform(policy.env_transform())
    td = env.reset()
    sim, cube = _lowered_sim(env, np.array([0.012, -0.008]))
    td = _observed(env, td)
    rollout = env.rollout(10, policy, auto_reset=False, tensordict=td, break_when_any_done=False)
    moves = rollout[CORRECTED].squeeze(-1)
    assert moves.any(), "the grasp the policy began is corrected"
    last = int(moves.nonzero()[-1])
    closing = rollout["action"][last + 1 : last + 1 + CFG.close_steps]
    assert len(closing) == CFG.close_steps
    assert torch.equal(closing, CLOSE.expand_as(closing)), "then closed in place, not abandoned"
    assert rollout[last + CFG.close_steps]["next", keys.GRIPPER_STATE].item() > 0.2
    assert (rollout["action"][last + 1 + CFG.close_steps :, 4] < 0).all(), "then the policy's actions pass again"
    env.close()


def test_no_object_in_reach_lets_the_closing_go_on_at_once():
    env, policy = _corrected_env()
    td = env.reset()
    _lowered_sim(env, np.array([0.0, 0.25]))  # the cube 25 cm aside
    td = _observed(env, td)
    rollout = env.rollout(4, policy, auto_reset=False, tensordict=td, break_when_any_done=False)
    assert not rollout[CORRECTED].any()
    assert torch.equal(rollout["action"][1], CLOSE), "after one look the policy's closing passes unchanged"
    assert int(rollout[keys.WRIST_REQUEST].sum()) == 1, "one look only"
    assert rollout[NOTHING_IN_REACH].squeeze(-1).tolist() == [False, True, False, False], "which found nothing"
    env.close()


def test_actions_that_do_not_close_pass_through_and_nothing_renders():
    correction = GraspCorrection(graspable_entities("cube-single"), CFG)
    td = TensorDict(
        {
            "action": torch.tensor([[0.3, -0.2, 0.1, 0.0, -1.0], [0.0, 0.0, 0.0, 0.0, 1.0]]),
            keys.GRIPPER_STATE: torch.tensor([[0.0], [0.9]]),  # the second gripper is already closed
            keys.EE_POS: torch.zeros(2, 3),
            keys.WRIST_DEPTH: torch.zeros(2, 32, 32),
            keys.WRIST_LABELS: torch.zeros(2, 32, 32, dtype=torch.uint8),
            keys.WRIST_CAMERA_POS: torch.zeros(2, 3),
            keys.WRIST_CAMERA_ROT: torch.eye(3).expand(2, 3, 3),
            keys.WRIST_SEEN: torch.zeros(2, 1, dtype=torch.bool),
            ("gc", "phase"): torch.zeros(2, 1, dtype=torch.long),
            ("gc", "steps"): torch.zeros(2, 1, dtype=torch.long),
        },
        batch_size=[2],
    )
    before = td["action"].clone()
    correction(td)
    assert torch.equal(td["action"], before) and not td[keys.WRIST_REQUEST].any()


def test_bad_bounds_are_refused():
    with pytest.raises(ValueError, match="tolerance"):
        GraspCorrectionConfig(tolerance=0.05, reach=0.03)
    with pytest.raises(ValueError, match="no graspable"):
        GraspCorrection([], CFG)


def test_graspable_objects_are_the_cubes():
    assert graspable_entities("cube-triple") == [2, 3, 4]
    assert graspable_entities("scene-direct") == [2]  # the scene's cube, not its buttons, drawer or window


def _episode(z, contact, gripper_cmd, gripper_state, corrected, pinch_z):
    """A stand-in episode tensordict for the diagnostics: the one cube's height and contact per step, and the
    pinch point's height (2 cm from the cube horizontally)."""
    t = len(z)
    cube = torch.zeros(t, 1, 3)
    cube[:, 0, 2] = torch.tensor(z)
    pinch = torch.zeros(t, 3)
    pinch[:, 0], pinch[:, 2] = 0.02, torch.tensor(pinch_z)
    action = torch.zeros(t, 5)
    action[:, 4] = torch.tensor(gripper_cmd)
    return TensorDict(
        {
            "action": action,
            keys.GRIPPER_STATE: torch.tensor(gripper_state)[:, None],
            CORRECTED: torch.tensor(corrected)[:, None],
            keys.EE_POS: pinch,
            keys.CUBE_POS: cube,
            "next": TensorDict(
                {keys.CUBE_POS: cube, keys.CONTACT: torch.tensor(contact)[:, None]},
                batch_size=[t],
            ),
        },
        batch_size=[t],
    )


def test_grasp_diagnostics_count_attempts_corrections_and_held_grasps():
    # steps: corrected move, close (attempt 1: lifted 3 cm in contact), open, close (attempt 2: not lifted)
    z = [0.02, 0.02, 0.02, 0.035, 0.05, 0.05, 0.02, 0.02, 0.02, 0.02]
    contact = [False, False, True, True, True, False, False, False, True, False]
    command = [0.0, 1.0, 1.0, 1.0, 1.0, -1.0, -1.0, 1.0, 1.0, 1.0]
    state = [0.0, 0.0, 0.4, 0.6, 0.6, 0.6, 0.1, 0.0, 0.5, 0.7]
    corrected = [True, False, False, False, False, False, False, False, False, False]
    pinch_z = [0.03, 0.02, 0.02, 0.035, 0.05, 0.05, 0.05, 0.05, 0.05, 0.05]  # attempt 2 closes 3 cm over the cube
    out = grasp_diagnostics(_episode(z, contact, command, state, corrected, pinch_z), "cube-single")
    offsets = out.pop("grasp_attempt_offsets")
    assert np.allclose(offsets, [[0.02, 0.0], [0.02, 0.03]])
    assert out == {
        "grasp_attempts": 2,
        "grasps_held": 1,
        "grasp_corrections": 1,
        "grasp_correction_steps": 1,
        "grasp_looks_nothing_in_reach": 0,
    }
    summary = summarise_grasps([{**out, "grasp_attempt_offsets": offsets}])
    assert summary["grasp_attempts_near"] == 2 and summary["grasp_attempts_near_high"] == 1


def test_a_grasp_corrected_worlddp_runs_under_collector_workers_with_grasp_records():
    from tests.test_hierarchical import SIZE, tiny_worlddp
    from worlddp.envs.suites import generate_suite
    from worlddp.eval.harness import Method, run_episodes, summarise
    from worlddp.eval.methods import with_grasp_correction

    policy = tiny_worlddp("cube-single")
    plain = Method("worlddp", "cube-single", policy, policy.primer(), SIZE, "fast")
    method = with_grasp_correction(plain, GraspCorrection(graspable_entities("cube-single"), CFG))
    assert method.info["grasp_correction"] and isinstance(method.policy, GraspCorrected)
    suite = generate_suite("cube-single", 2, seed=5)
    one, _ = run_episodes(method, suite, budget=6, workers=2, seed=3, progress=False)  # a MultiSyncCollector
    assert [r["episode"] for r in one] == [0, 1], "the env transform travels to worker processes"
    assert {"grasp_attempts", "grasps_held", "grasp_corrections", "grasp_correction_steps"} <= set(one[0])
    summary = summarise(one, "cube-single", 1)
    assert summary["grasp_attempts"] == sum(r["grasp_attempts"] for r in one)


def test_the_grasp_config_refuses_a_misspelt_key_and_defaults_follow_the_method():
    from omegaconf import OmegaConf

    from worlddp.eval.methods import grasp_config, grasp_correction_on

    cfg = OmegaConf.create({"method": {"name": "worlddp"}, "grasp_correction": None, "grasp": {"reach": 0.02}})
    assert grasp_config(cfg).reach == 0.02 and grasp_correction_on(cfg)
    assert not grasp_correction_on(OmegaConf.merge(cfg, {"method": {"name": "dp"}}))
    assert not grasp_correction_on(OmegaConf.merge(cfg, {"grasp_correction": False}))
    with pytest.raises(ValueError, match="unknown key.*'rech'"):
        grasp_config(OmegaConf.merge(cfg, {"grasp": {"rech": 0.02}}))
