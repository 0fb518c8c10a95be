"""A per-move penalty for a slide that moves without the arm (entity-state scene; not in the paper).

With 16-step subgoals the planner still finds moves in which the world model opens the drawer 10 cm while
the imagined end effector leaves the handle (``docs/entity-track.md``, "Subgoals whose time scale follows
the move"); real 16-step play moves that slide the drawer or the window end with the arm a median 4.5 cm
from its handle (``benchmarks/pull_coupling.py``). ``SlideCoupling`` charges a move whose imagined end
effector ends farther than ``limit`` from a slide's handle ``weight`` x that slide token's mean squared move,
the units of the object-slot cost: with ``weight`` 2 such a move costs more than it gains.
"""

from __future__ import annotations

import torch
import torch.nn as nn

from worlddp.planning.cost import FIRST_OBJECT_SLOT
from worlddp.planning.grasp_goal import GraspGoal

DECOUPLED_WEIGHT = 2.0


class SlideCoupling(nn.Module):
    """Entity tokens before and after a move (..., N, 9) twice -> (..., 1) the penalty of the slides
    (``slides``: object indices) that moved while the end effector ended farther than ``limit`` (m) from
    their handles (``reach``: where it acts on each object)."""

    def __init__(self, reach: GraspGoal, slides: list[int], limit: float, weight: float = DECOUPLED_WEIGHT):
        super().__init__()
        if not slides:
            raise ValueError("the task has no drawer or window: the slide coupling needs a scene task")
        if not limit > 0 or not weight > 0:
            raise ValueError(f"the slide coupling's limit ({limit} m) and weight ({weight}) must be > 0")
        self.reach, self.slides, self.limit, self.weight = reach, list(slides), float(limit), float(weight)

    def forward(self, before: torch.Tensor, after: torch.Tensor) -> torch.Tensor:
        gap = self.reach.reach_distances(self.reach.encoder.features(after))[..., self.slides]  # (..., S) in m
        rows = [FIRST_OBJECT_SLOT + i for i in self.slides]
        moved = (after - before)[..., rows, :].pow(2).mean(-1)  # (..., S)
        return self.weight * (moved * (gap > self.limit)).sum(-1, keepdim=True)
