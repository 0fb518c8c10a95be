"""Subgoals whose time scale follows the move (entity-state scene; not in the paper).

A real play move that opens the drawer in 33 steps ends with the arm a median 18 cm from the handle
(``benchmarks/pull_coupling.py``): a 33-step subgoal of a pull asks the diffusion policy to grasp, pull and
let go within one subgoal. ``TimeScaledSubgoals`` plans with a second, shorter-gap planner while the drawer's
or the window's handle is touched (the contact head sees it, or the end effector is at its reach position),
and with the task's planner elsewhere. Each plan's subgoals are tracked for its own planner's gap; a plan
ends early where the observation after a subgoal calls for the other time scale (``steps_for``).
"""

from __future__ import annotations

import torch
import torch.nn as nn

from worlddp.planning.grasp_goal import GraspGoal
from worlddp.policy.hierarchical import PlannedSubgoals, SubgoalPlan, reached_objects


def _padded(frames: torch.Tensor, horizon: int) -> torch.Tensor:
    """(R, T, N, d) -> (R, horizon, N, d), the last frame repeated."""
    return torch.cat([frames, frames[:, -1:].expand(-1, horizon - frames.shape[1], -1, -1)], dim=1)


class TimeScaledSubgoals(nn.Module):
    """Plans with ``near`` (subgoals every ``near_steps``) in the rows where one of ``slides`` is touched,
    and with ``far`` (every ``far_steps``) in the others; both sources share stages and options.

    Args:
        far, near: ``PlannedSubgoals`` on the same world model, of the two gaps.
        far_steps, near_steps: env steps each of their subgoals is tracked (their planners' gaps).
        slides: the objects (indices among the task's) whose touch calls for ``near``
            (``worlddp.envs.entities.slide_objects``).
        reach: where the end effector reaches each object (``GraspGoal``, entity states).
    """

    def __init__(
        self,
        far: PlannedSubgoals,
        near: PlannedSubgoals,
        far_steps: int,
        near_steps: int,
        slides: list[int],
        reach: GraspGoal,
    ):
        super().__init__()
        if not slides:
            raise ValueError("the task has no drawer or window to pull: time-scaled subgoals need a scene task")
        if not 1 <= near_steps < far_steps:
            raise ValueError(
                f"the near time scale ({near_steps} steps per subgoal) must be shorter than the far one ({far_steps})"
            )
        self.far, self.near, self.reach = far, near, reach
        self.far_steps, self.near_steps, self.slides = int(far_steps), int(near_steps), list(slides)
        self.horizon = max(far.horizon, near.horizon)

    def touching(self, slots: torch.Tensor) -> torch.Tensor:
        """(R, N, d) observed slots -> (R,) bool: a slide's handle touched."""
        return reached_objects(self.far.planner.env.cost, self.reach, slots)[:, self.slides].any(-1)

    def steps_for(self, slots: torch.Tensor) -> torch.Tensor:
        """(R, N, d) observed slots -> (R,) the env steps per subgoal their time scale calls for."""
        return torch.where(self.touching(slots), self.near_steps, self.far_steps)

    def ends_plan(self, slots: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        return self.far.ends_plan(slots, target)

    def forward(self, slots, goal, stage, ee_pos, ee_vel, chosen, start_distance) -> SubgoalPlan:
        near = self.touching(slots)  # (R,)
        frames = torch.empty(len(slots), self.horizon, *slots.shape[1:], device=slots.device)
        target, planned_stage = torch.empty(slots.shape[:-1], device=slots.device), stage.clone()
        length, steps = torch.empty_like(stage), torch.empty_like(stage)
        inputs = (slots, goal, stage, ee_pos, ee_vel, chosen, start_distance)
        for rows, source, every in ((~near, self.far, self.far_steps), (near, self.near, self.near_steps)):
            if not rows.any():
                continue
            plan = source(*(x[rows] for x in inputs))
            frames[rows], target[rows] = _padded(plan.frames, self.horizon), plan.target
            planned_stage[rows], length[rows], steps[rows] = plan.stage, plan.frames.shape[1], every
        return SubgoalPlan(frames, target, planned_stage, length, steps)
