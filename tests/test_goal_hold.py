"""The goal hold (worlddp.policy.hold): which objects it looks at, the pose it keeps, and the hierarchical
policy holding under ``env.rollout`` on entity states where the episode is at its goal, and only there."""

from __future__ import annotations

from dataclasses import replace

import pytest
import torch
from tensordict import TensorDict

from worlddp.envs import keys, make_env
from worlddp.envs.simulator import TRANSLATION_PER_UNIT
from worlddp.envs.suites import EpisodeSuite, generate_suite
from worlddp.eval.diagnostics import episode_diagnostics
from worlddp.policy.hierarchical import HierarchicalPolicy, scored_objects
from worlddp.policy.hold import GoalHold, at_goal
from worlddp.policy.keys import GOAL, HELD_POS, HOLDING, OBSERVED, START_DISTANCE

from .test_entity_states import _unit_encoder, tiny_state_worlddp

SCENE = "scene-direct"  # slots: robot, background, cube, button 0, button 1, drawer, window


def test_an_object_is_at_its_goal_within_a_tenth_of_the_start_distance_and_the_unscored_cube_never_counts():
    goal = torch.zeros(3, 7, 4)
    slots = goal.clone()
    start = torch.tensor([[0.0, 0.0, 0.0, 1.0, 0.0]]).expand(3, 5)  # only the drawer (object 3) had to move
    slots[0, 5, 0] = 0.19  # drawer: mean squared distance 0.19^2 / 4 = 0.009 <= 0.01 x 1 ...
    slots[1, 5, 0] = 0.21  # ... 0.011 is not
    slots[:, 2] = 5.0  # the scene's cube far from its goal in every row: it is not scored
    slots[2, 0] = 5.0  # only the arm differs: at the goal
    assert at_goal(slots, goal, start, scored_objects(SCENE)).tolist() == [True, False, True]
    assert not at_goal(slots, goal, start, [0, 1, 2, 3, 4]).any(), "scoring the cube would keep every row playing"
    with pytest.raises(ValueError, match="at least one object"):
        GoalHold([])


def test_the_hold_keeps_the_pose_where_the_goal_was_reached_and_moves_back_to_it():
    hold = GoalHold(scored_objects(SCENE))
    goal = torch.zeros(2, 7, 4)
    step = TensorDict(
        {
            OBSERVED: goal.clone(),
            GOAL: goal,
            START_DISTANCE: torch.ones(2, 5),
            keys.EE_POS: torch.tensor([[0.40, 0.00, 0.10], [0.40, 0.00, 0.10]]),
            HOLDING: torch.tensor([[False], [True]]),
            HELD_POS: torch.tensor([[0.0, 0.0, 0.0], [0.41, 0.00, 0.30]]),
            "action": torch.full((2, 5), 0.7),
        },
        batch_size=[2],
    )
    out = hold(step.clone())
    assert out[HOLDING].all()
    assert torch.equal(out[HELD_POS][0], step[keys.EE_POS][0]), "a hold that begins keeps this step's pose"
    assert torch.equal(out[HELD_POS][1], torch.tensor([0.41, 0.00, 0.30])), "a hold that goes on keeps its pose"
    assert torch.equal(out["action"][0], torch.zeros(5)), "at the kept pose: no move, yaw and gripper unchanged"
    expected = torch.tensor([0.01 / TRANSLATION_PER_UNIT, 0.0, 1.0, 0.0, 0.0])  # 20 cm up clips to one unit
    assert torch.allclose(out["action"][1], expected, atol=1e-5)
    step[OBSERVED][:, 3] = 5.0  # a button left its goal: both play their own action again
    played = hold(step)
    assert not played[HOLDING].any() and torch.equal(played["action"], torch.full((2, 5), 0.7))


def _rollout(episodes: EpisodeSuite, hold: bool, steps: int = 6):
    encoder = _unit_encoder(SCENE)
    policy = tiny_state_worlddp(SCENE, encoder)
    if hold:
        policy = HierarchicalPolicy(policy.scheduler, policy.executor, GoalHold(scored_objects(SCENE)))
    env = make_env(SCENE, seed=0, episodes=episodes, budget=steps, render=False)
    env.append_transform(policy.primer())
    rollout = env.rollout(steps, policy)
    env.close()
    return rollout


def test_the_policy_holds_still_at_the_goal_and_plays_away_from_it():
    away = generate_suite(SCENE, num_episodes=1, seed=0)
    episode = away.episodes[0]
    there = EpisodeSuite(SCENE, 0, [replace(episode, goal=episode.start)])
    held = _rollout(there, hold=True)
    assert held[HOLDING].all() and held["action"][0].abs().max() == 0, "at the goal from the first step: no move"
    assert held["action"][:, 3:].abs().max() == 0, "yaw and gripper unchanged while held"
    kept = held[HELD_POS]
    assert torch.equal(kept, held[0][keys.EE_POS].expand_as(kept)), "the pose of the first step is kept"
    assert held["action"].abs().max() < 0.2, "the arm at rest drifts little"
    assert episode_diagnostics(held, SCENE)["held_steps"] == 6
    assert _rollout(there, hold=False)["action"].abs().max() > 0, "without the hold the same episode plays on"
    playing = _rollout(away, hold=True)
    assert not playing[HOLDING].any() and playing["action"].abs().max() > 0
