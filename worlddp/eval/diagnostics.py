"""Per-episode diagnostics: where an episode stands against its goal at every step, how the subgoals
were tracked, and which level of the hierarchy a failed episode points at.

Distances are those of the success criteria, per scored object: cubes in metres to their targets; in
the scene, each button 0 (as in the goal) or 1, the drawer and the window their slide distance in
metres (the scene's cube is not scored). The failure level of a failed WorldDP episode:

* ``planning``: the planner's best plan does not bring the target objects' slots near the goal even in
  imagination (median imagined / observed cost ratio above ``PLAN_RATIO_OK``);
* ``tracking``: the plans do, but the diffusion policy does not reach the subgoals (median observed
  distance to a subgoal at the end of its tracking above ``TRACKING_RATIO_OK`` x the move it asked for);
* ``world model``: plans and tracking both look right in slot space, yet the objects are not at their
  goals: the imagined states and the real ones part ways (or the OCE does not see the difference);
* ``policy`` for methods without a planner (DP alone).

Episodes of a trajectory suite start at a frame of play, some with an object already in the gripper's
hold (``start_contact``: the gripper touches an object at the first step); success is also given apart for
the episodes that start so and for the others, since the two ask different things of the planner (keep
carrying, or go and take the object).
"""

from __future__ import annotations

import statistics

import torch
from tensordict import TensorDictBase

from worlddp.envs import get_task, keys
from worlddp.planning.grasp_goal import is_grasp_plan
from worlddp.policy.keys import HOLDING, PLAN_RATIO, PLAN_SECONDS, SUBGOAL_STEPS, TARGET, TRACKING

PLAN_RATIO_OK = 0.5
TRACKING_RATIO_OK = 1.0


def scored_names(task: str) -> list[str]:
    spec = get_task(task)
    if spec.is_scene:
        return ["button_0", "button_1", "drawer", "window"]
    return list(spec.objects)


def scored_distances(steps: TensorDictBase, task: str) -> torch.Tensor:
    """(T, K) distances of the K scored objects to their goals at each step of ``steps`` (privileged state)."""
    if get_task(task).is_scene:
        buttons = (steps.get(keys.BUTTON_STATES) != steps.get(keys.GOAL_BUTTON_STATES)).float()  # (T, 2)
        drawer = (steps.get(keys.DRAWER_POS) - steps.get(keys.GOAL_DRAWER_POS)).abs()
        window = (steps.get(keys.WINDOW_POS) - steps.get(keys.GOAL_WINDOW_POS)).abs()
        return torch.cat([buttons, drawer, window], dim=-1)
    return (steps.get(keys.CUBE_POS) - steps.get(keys.GOAL_CUBE_POS)).norm(dim=-1)  # (T, C)


def episode_diagnostics(episode: TensorDictBase, task: str) -> dict:
    """Distances (initial, final, best, and every step), success at any step, tracking and plan ratios."""
    names = scored_names(task)
    initial = scored_distances(episode[:1], task)[0]
    after = scored_distances(episode["next"], task)  # (T, K): after each step
    out = {
        "objects": names,
        "initial_distance": initial.tolist(),
        "final_distance": after[-1].tolist(),
        "best_distance": after.min(0).values.tolist(),
        "distance_curve": [round(v, 4) for v in after.mean(-1).tolist()],
        "success_any_step": bool(episode["next", keys.SUCCESS].any()),
        "start_contact": bool(episode[0].get(keys.CONTACT).any()),
    }
    if get_task(task).is_scene:  # which way the goal slides each (drawer open: -0.16 m; window open: 0.2 m)
        first = episode[0]
        out["drawer_opens"] = bool(first[keys.GOAL_DRAWER_POS].item() < first[keys.DRAWER_POS].item())
        out["window_opens"] = bool(first[keys.GOAL_WINDOW_POS].item() > first[keys.WINDOW_POS].item())
    tracking = episode.get(TRACKING, None)
    if tracking is not None:
        ended = tracking.abs().sum(-1) > 0
        out["tracking"] = [[round(err, 5), round(move, 5)] for err, move in tracking[ended].tolist()]
    ratios = episode.get(PLAN_RATIO, None)
    if ratios is not None:
        out["plan_ratios"] = [round(r, 4) for r in ratios[ratios > 0].tolist()]
    seconds, target = episode.get(PLAN_SECONDS, None), episode.get(TARGET, None)
    if seconds is not None and target is not None:  # planned subgoals: which plans were grasp-first's
        out["grasp_plans"] = int(is_grasp_plan(target[seconds.squeeze(-1) > 0]).sum())
    steps = episode.get(SUBGOAL_STEPS, None)
    if seconds is not None and steps is not None:  # each plan's env steps per subgoal (two with slide_gap)
        out["plan_steps"] = steps[seconds.squeeze(-1) > 0].flatten().tolist()
    holding = episode.get(HOLDING, None)
    if holding is not None:  # the goal hold (worlddp.policy.hold): steps whose action it zeroed
        out["held_steps"] = int(holding.sum())
    return out


def failure_level(record: dict) -> str | None:
    """Which level a failed episode points at (None for a success); see the module docstring."""
    if record["success"]:
        return None
    if "plan_ratios" not in record:
        return "policy"
    if record["plan_ratios"] and statistics.median(record["plan_ratios"]) > PLAN_RATIO_OK:
        return "planning"
    ratios = [err / move for err, move in record.get("tracking", []) if move > 0]
    if ratios and statistics.median(ratios) > TRACKING_RATIO_OK:
        return "tracking"
    return "world model"


def summarise_diagnostics(records: list[dict]) -> dict:
    """Medians over episodes: final / initial distance (mean over scored objects), success at any step,
    tracking ratio, plan ratio, and the count of failed episodes per level."""

    def ratio(r):
        initial = sum(r["initial_distance"]) / len(r["initial_distance"])
        return (sum(r["final_distance"]) / len(r["final_distance"])) / max(initial, 1e-9)

    out = {
        "median_final_over_initial": statistics.median(ratio(r) for r in records) if records else None,
        "success_any_step": sum(r["success_any_step"] for r in records) / max(1, len(records)),
        "undone": sum(r["success_any_step"] and not r["success"] for r in records),  # at the goal once, not at the end
    }
    for name, starts in (("contact", True), ("free", False)):
        rows = [r for r in records if r.get("start_contact") is starts]
        out[f"episodes_start_{name}"] = len(rows)
        out[f"success_start_{name}"] = sum(r["success"] for r in rows) / len(rows) if rows else None
    tracking = [err / move for r in records for err, move in r.get("tracking", []) if move > 0]
    plans = [p for r in records for p in r.get("plan_ratios", [])]
    out["median_tracking_ratio"] = statistics.median(tracking) if tracking else None
    out["median_plan_ratio"] = statistics.median(plans) if plans else None
    if any("grasp_plans" in r for r in records):
        out["grasp_plans"] = sum(r.get("grasp_plans", 0) for r in records)
    if any("plan_steps" in r for r in records):  # plans per time scale, {steps per subgoal: plans}
        steps = [k for r in records for k in r.get("plan_steps", [])]
        out["plans_by_steps"] = {k: steps.count(k) for k in sorted(set(steps))}
    if any("held_steps" in r for r in records):
        out["episodes_held"] = sum(r.get("held_steps", 0) > 0 for r in records)
    levels = [r["failure_level"] for r in records if r.get("failure_level")]
    out["failures"] = {level: levels.count(level) for level in sorted(set(levels))}
    return out
