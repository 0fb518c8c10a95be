"""Trajectory suites (the paper's protocol): held-out play seeds, starts that already satisfy the goal
rejected, scene-direct goals that change exactly one object; and the one time scale from the world
model's training windows to the planner."""

from __future__ import annotations

import numpy as np
import pytest

from worlddp.data.trajectory_suite import (
    TRAJECTORY_PLAY_SEED,
    changed_objects,
    check_held_out,
    pair_category,
    replay_play_frames,
    trajectory_suite,
)
from worlddp.envs import get_task
from worlddp.envs.state import ObjectState
from worlddp.envs.suites import EpisodeSuite, ManifestError, load_suite
from worlddp.planning.config import PlannerConfig, check_time_scale


def _object_states(task: str, suite):
    sim = get_task(task).make_simulator(image_size=32, look="fast")
    try:
        out = []
        for episode in suite.episodes:
            sim.set_state(episode.start)
            start = sim.object_state()
            sim.set_state(episode.goal)
            out.append((start, sim.object_state()))
        return out
    finally:
        sim.close()


def test_cube_single_trajectory_suite_is_held_out_unsolved_and_saved_with_its_provenance(tmp_path):
    suite = trajectory_suite("cube-single", 3, offset=20)
    assert (
        suite.kind == "trajectory"
        and suite.provenance["play_seed"] == TRAJECTORY_PLAY_SEED
        and suite.provenance["offset"] == 20
    )
    spec = get_task("cube-single")
    for start, goal in _object_states("cube-single", suite):
        assert not spec.success(start, goal).success, "a start that already satisfies its goal is rejected"
    steps = [e["start_step"] for e in suite.provenance["episodes"]]
    assert all(0 <= t <= 20 for t in steps)
    again = load_suite(suite.save(tmp_path / "suite.json"), task="cube-single")
    assert again.provenance == suite.provenance and np.array_equal(
        again.episodes[1].goal.qpos, suite.episodes[1].goal.qpos
    )
    with pytest.raises(ManifestError, match="collected with seed 10007"):
        check_held_out(suite, {"seed": TRAJECTORY_PLAY_SEED, "oracle": "plan"}, "data/x")
    check_held_out(suite, {"seed": 0, "oracle": "plan"}, "data/x")  # the default training seed is another


def test_a_saved_trajectory_suite_replays_its_play_episodes_from_start_to_goal(tmp_path):
    suite = load_suite(trajectory_suite("cube-single", 2, offset=20).save(tmp_path / "suite.json"))
    frames = replay_play_frames(suite, [0, 5, 20])
    assert len(frames) == 2
    for episode, (states, actions) in zip(suite.episodes, frames):
        assert np.allclose(states[0].qpos, episode.start.qpos) and np.allclose(states[-1].qpos, episode.goal.qpos)
        assert tuple(actions.shape) == (20, 5) and actions.abs().max() <= 1
    assert not np.allclose(frames[0][0][1].qpos, frames[0][0][0].qpos), "the middle frame is 5 steps on"
    with pytest.raises(ValueError, match=r"must lie in 0\.\.20"):
        replay_play_frames(suite, [0, 21])
    layouts = EpisodeSuite("cube-single", 0, suite.episodes)
    with pytest.raises(ManifestError, match="only a trajectory suite"):
        replay_play_frames(layouts, [0])


def test_scene_direct_trajectory_episodes_change_exactly_one_scored_object():
    suite = trajectory_suite("scene-direct", 2, offset=60)
    for (start, goal), episode in zip(_object_states("scene-direct", suite), suite.episodes):
        changed = changed_objects(start, goal)
        assert len(changed) == 1
        assert episode.category == ("button" if changed[0].startswith("button") else changed[0])


def _scene(buttons, drawer=0.0, window=0.0) -> ObjectState:
    return ObjectState(cube_pos=np.zeros((1, 3)), button_states=np.array(buttons), drawer_pos=drawer, window_pos=window)


def test_pair_categories_of_the_scene_tasks():
    direct, composite = get_task("scene-direct"), get_task("scene-composite")
    assert pair_category(direct, _scene([0, 0]), _scene([1, 0])) == (True, "button")
    assert pair_category(direct, _scene([1, 0]), _scene([1, 0], drawer=-0.16)) == (True, "drawer")
    assert pair_category(direct, _scene([0, 0]), _scene([1, 0], drawer=-0.16))[0] is False, "two objects changed"
    assert pair_category(direct, _scene([0, 0]), _scene([0, 0], drawer=-0.01))[0] is False, (
        "within tolerance: already solved"
    )
    assert pair_category(composite, _scene([0, 1]), _scene([1, 1], drawer=-0.16)) == (True, "drawer"), (
        "locked drawer moved"
    )
    assert pair_category(composite, _scene([1, 1]), _scene([1, 1], drawer=-0.16))[0] is False, "the drawer was unlocked"


def test_a_planner_outside_the_world_models_training_windows_is_refused_naming_both_numbers():
    check_time_scale(PlannerConfig(planning_horizon=3, gap=33), window=100, n_frames=5)
    with pytest.raises(ValueError, match=r"T x gap = 3 x 40 = 120 env steps.*spanning at most 99 steps"):
        check_time_scale(PlannerConfig(planning_horizon=3, gap=40), window=100, n_frames=5)
    with pytest.raises(ValueError, match=r"gap=30 env steps per latent action.*moves of at most 8 steps"):
        check_time_scale(PlannerConfig(planning_horizon=1, gap=30), window=12, n_frames=5)
    with pytest.raises(ValueError, match="fixed moves of stride=25 steps: use planner.gap=25"):
        check_time_scale(PlannerConfig(planning_horizon=3, gap=20), window=100, n_frames=4, stride=25)


def test_the_pipeline_dry_run_refuses_a_planner_the_world_model_cannot_imagine():
    from worlddp.pipeline.dry_run import composed, dry_run

    exp = composed(
        "pipeline", ["experiment=paper-cube-single", 'experiment.evaluate=["planner.gap=50"]'], resolve=False
    ).experiment
    with pytest.raises(ValueError, match=r"3 x 50 = 150 env steps.*dynamics.window of at least 151"):
        dry_run(exp, log=lambda line: None)
