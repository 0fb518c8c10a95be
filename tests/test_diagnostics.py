"""Per-episode diagnostics: distances of the scored objects from privileged state, and the level a failed
episode is put at."""

from __future__ import annotations

import torch
from tensordict import TensorDict

from worlddp.envs import keys
from worlddp.eval.diagnostics import (
    episode_diagnostics,
    failure_level,
    scored_names,
    summarise_diagnostics,
)
from worlddp.eval.harness import summarise
from worlddp.policy.keys import PLAN_RATIO, TRACKING


def _cube_episode(distances: list[float], start_contact: bool = False) -> TensorDict:
    """A cube-single episode whose cube lies ``distances[t]`` metres from its goal along x after step t, the
    gripper touching it at the first step when ``start_contact``."""
    steps = len(distances)
    goal = torch.zeros(steps, 1, 3)
    after = torch.zeros(steps, 1, 3)
    after[:, 0, 0] = torch.tensor(distances)
    before = torch.cat([torch.tensor([[[0.3, 0.0, 0.0]]]), after[:-1]])
    success = torch.tensor(distances)[:, None] <= 0.12
    tracking = torch.zeros(steps, 2)
    tracking[2] = torch.tensor([0.5, 1.0])
    plan_ratio = torch.zeros(steps, 1)
    plan_ratio[0] = 0.2
    contact = torch.zeros(steps, 1, dtype=torch.bool)
    contact[0] = start_contact
    return TensorDict(
        {
            keys.CUBE_POS: before,
            keys.CONTACT: contact,
            keys.GOAL_CUBE_POS: goal,
            TRACKING: tracking,
            PLAN_RATIO: plan_ratio,
            "next": {keys.CUBE_POS: after, keys.GOAL_CUBE_POS: goal, keys.SUCCESS: success},
        },
        batch_size=[steps],
    )


def test_distances_success_at_any_step_tracking_and_plans_of_an_episode():
    record = episode_diagnostics(_cube_episode([0.25, 0.10, 0.20]), "cube-single")
    assert record["objects"] == ["cube"]
    assert [round(v, 3) for v in record["initial_distance"] + record["final_distance"] + record["best_distance"]] == [
        0.3,
        0.2,
        0.1,
    ]
    assert record["success_any_step"] and record["tracking"] == [[0.5, 1.0]] and record["plan_ratios"] == [0.2]
    assert record["start_contact"] is False
    assert episode_diagnostics(_cube_episode([0.25, 0.1, 0.2], start_contact=True), "cube-single")["start_contact"]
    assert scored_names("scene-direct") == ["button_0", "button_1", "drawer", "window"], (
        "the scene's cube is not scored"
    )


def test_a_failed_episode_is_put_at_the_level_its_figures_point_at():
    base = {"success": False, "tracking": [[0.2, 1.0]], "plan_ratios": [0.2]}
    assert failure_level(base | {"success": True}) is None
    assert failure_level({"success": False}) == "policy"
    assert failure_level(base | {"plan_ratios": [0.9, 0.8]}) == "planning"
    assert failure_level(base | {"tracking": [[1.2, 1.0], [0.9, 0.5]]}) == "tracking"
    assert failure_level(base) == "world model"
    records = [
        base
        | {
            "initial_distance": [0.2],
            "final_distance": [0.1],
            "success_any_step": False,
            "failure_level": "world model",
            "start_contact": True,
        },
        base
        | {"initial_distance": [0.2], "final_distance": [0.3], "success_any_step": True, "failure_level": "planning"},
    ]
    records.append(records[0] | {"success": True, "failure_level": None, "start_contact": False})
    summary = summarise_diagnostics(records)
    assert abs(summary["median_final_over_initial"] - 0.5) < 1e-9 and summary["success_any_step"] == 1 / 3
    assert summary["failures"] == {"planning": 1, "world model": 1}
    assert summary["undone"] == 1, "the planning failure was at its goal at some step"
    # the episode without the key (an older record) counts in neither group
    assert (summary["episodes_start_contact"], summary["success_start_contact"]) == (1, 0.0)
    assert (summary["episodes_start_free"], summary["success_start_free"]) == (1, 1.0)


def _scene_episode(drawer: tuple[float, float], window: tuple[float, float]) -> TensorDict:
    """A two-step scene episode: drawer and window (start, goal) positions, neither moving."""
    state = {
        keys.BUTTON_STATES: torch.zeros(2, 2, dtype=torch.long),
        keys.GOAL_BUTTON_STATES: torch.zeros(2, 2, dtype=torch.long),
        keys.DRAWER_POS: torch.full((2, 1), drawer[0]),
        keys.GOAL_DRAWER_POS: torch.full((2, 1), drawer[1]),
        keys.WINDOW_POS: torch.full((2, 1), window[0]),
        keys.GOAL_WINDOW_POS: torch.full((2, 1), window[1]),
    }
    after = state | {keys.SUCCESS: torch.zeros(2, 1, dtype=torch.bool)}
    return TensorDict(state | {keys.CONTACT: torch.zeros(2, 5, dtype=torch.bool), "next": after}, batch_size=[2])


def test_scene_episodes_say_which_way_drawer_and_window_slide_and_success_is_split_by_it():
    opening = episode_diagnostics(_scene_episode((-0.02, -0.16), (0.1, 0.1)), "scene-direct")
    closing = episode_diagnostics(_scene_episode((-0.1, 0.0), (0.2, 0.0)), "scene-direct")
    assert (opening["drawer_opens"], opening["window_opens"]) == (True, False), "drawer open: -0.16 m"
    assert (closing["drawer_opens"], closing["window_opens"]) == (False, False), "window open: 0.2 m"
    grasps = dict.fromkeys(
        [
            "grasp_attempts",
            "grasps_held",
            "grasp_corrections",
            "grasp_correction_steps",
            "grasp_looks_nothing_in_reach",
        ],
        0,
    )
    common = grasps | {
        "grasp_attempt_offsets": [],
        "success_ogbench": False,
        "buttons_match": False,
        "plan_seconds": [],
    }
    records = [
        opening | common | {"category": "drawer", "success": False, "failure_level": "world model"},
        closing | common | {"category": "drawer", "success": True, "failure_level": None},
        closing | common | {"category": "window", "success": True, "failure_level": None},
        closing
        | common
        | {"category": "button", "success": True, "failure_level": None, "initial_distance": [0, 1, 0, 0]},
    ]
    summary = summarise(records, "scene-direct", 0)
    assert (summary["success_drawer_open"], summary["episodes_drawer_open"]) == (0.0, 1)
    assert (summary["success_drawer_close"], summary["success_window_close"]) == (1.0, 1.0)
    assert (summary["success_window_open"], summary["episodes_window_open"]) == (None, 0)
    assert (summary["episodes_button_0"], summary["success_button_1"]) == (0, 1.0), "the button whose state differs"
    composite = summarise(records[:3], "scene-composite", 0)  # the same split where a button unlocks the slide
    assert (composite["success_drawer_open"], composite["success_drawer_close"]) == (0.0, 1.0)
    assert (composite["episodes_window_close"], composite["button_press"]) == (1, 0.0)
