"""``HierarchicalPolicy``: WorldDP as one TorchRL policy (paper Algorithm 1 and "Hierarchical Execution").

When the current plan's subgoals are used up, the ``SubgoalScheduler`` encodes the observation, plans
with the configured planner on the latent env towards the goal slots (for the objects of the current
stage) and keeps the best particle's imagined frames as subgoals. Each subgoal is tracked by the
diffusion-policy ``ChunkExecutor`` for ``steps_per_subgoal`` env steps, then the next one; after the
last, the next stage is planned from a fresh observation (cube-triple: one cube per stage; scene-
composite: buttons, then drawer and window; the stages cycle, an MPC loop). All state lives in the
tensordict (``primer()``), so the policy runs under ``env.rollout`` and TorchRL collectors. The subgoal
source is swappable: ``GeneratedSubgoals`` (a diffusion model proposing one subgoal at a time) is HECRL*.
"""

from __future__ import annotations

import torch
import torch.nn as nn
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase, TensorDictSequential
from torchrl.data import Unbounded
from torchrl.envs import TensorDictPrimer

from worlddp.envs import keys
from worlddp.modules.diffusion import DiffusionPolicy, policy_context
from worlddp.planning import (
    INIT_MEANS,
    SUBGOALS,
    SamplingPlanner,
    planning_start,
    select_targets,
)
from worlddp.planning.seeds import KeypointSeeds
from worlddp.policy.executor import (
    IS_INIT,
    STEP,
    ChunkExecutor,
    flat_reader,
    synced_clock,
    write_flat,
)

PLANNED = ("hl", "subgoals")  # (T, N, d): the imagined frames of the current plan
SUBGOAL = ("hl", "subgoal")  # (N, d): the one being tracked
INDEX = ("hl", "index")  # (1,): which subgoal; T = none left
COUNT = ("hl", "count")  # (1,): env steps spent on it so far
STAGE = ("hl", "stage")  # (1,): plans made this episode (the stage is STAGE mod the number of stages)
GOAL = ("hl", "goal_slots")  # (N, d): the final goal, encoded at the first step
PLAN_SECONDS = ("hl", "plan_seconds")  # (1,): wall time of the plan made at this step (0: none), encoding included
TARGET = ("hl", "target_mask")  # (N,): the slots the last plan's cost looked at
NEVER = 2**31  # a DP step count that forces a new chunk

DEFAULT_STAGES = {
    "cube-single": ["all"],
    "cube-triple": [0, 1, 2],  # one cube per stage, in this order
    "scene-direct": ["most_changed"],  # the one object whose slot differs most from the goal's
    "scene-composite": [[1, 2], [3, 4]],  # buttons first, then drawer and window
}


class PlannedSubgoals(nn.Module):
    """WorldDP's subgoals: the planner's best imagined frames towards the goal, the cost looking at the
    objects of the current stage (``select_targets``: "all", "most_changed", "image", an index, a list).

    Args:
        planner: a ``SamplingPlanner`` on a ``LatentEnv`` with one frame of history.
        stages: per stage, the cost's target.
        seeds: optional keypoint seeds for the particle filter (read ``ee_pos``).
        num_objects: the task's objects (needed for states without object slots: patches).
    """

    def __init__(self, planner: SamplingPlanner, stages: list, seeds: KeypointSeeds | None = None, num_objects: int | None = None):
        super().__init__()
        if planner.env.observation_spec["slot_history"].shape[0] != 1:
            raise ValueError("the hierarchical policy plans from the current frame only: build the latent env with history=1")
        if not stages:
            raise ValueError("stages must list at least one target")
        self.planner, self.seeds, self.stages, self.num_objects = planner, seeds, list(stages), num_objects
        self.horizon = planner.planning_horizon

    def forward(self, slots, goal, stage, ee_pos, ee_vel) -> tuple[torch.Tensor, torch.Tensor]:
        """Subgoals (R, T, N, d) and target masks (R, N) for R rows at their stages (R,)."""
        targets = [select_targets(slots[i], goal[i], self.stages[int(stage[i]) % len(self.stages)], self.num_objects) for i in range(len(slots))]
        mask, ref = torch.stack([t[0] for t in targets]), torch.stack([t[1] for t in targets])
        start = planning_start(slots[:, None], goal, mask, ref)
        if self.seeds is not None:
            start.set(INIT_MEANS, self.seeds(ee_pos))
        return self.planner(start)[SUBGOALS], mask


class GeneratedSubgoals(nn.Module):
    """HECRL*'s subgoals: one frame of slots sampled by a diffusion model from the current slots, the
    goal slots and the end effector (``worlddp.train.baseline_stages``), towards the whole goal."""

    horizon = 1

    def __init__(self, generator: DiffusionPolicy, inference_steps: int | None = None):
        super().__init__()
        self.generator, self.inference_steps = generator.eval(), inference_steps

    def forward(self, slots, goal, stage, ee_pos, ee_vel) -> tuple[torch.Tensor, torch.Tensor]:
        subgoal = self.generator.sample(policy_context(slots, goal, ee_pos, ee_vel), self.inference_steps)  # (R, N, d)
        return subgoal[:, None], torch.ones(slots.shape[:-1], device=slots.device)


class SubgoalScheduler(TensorDictModuleBase):
    """Asks its subgoal source for new subgoals when they run out and exposes the current one at
    ``("hl", "subgoal")``.

    Args:
        source: ``PlannedSubgoals`` (WorldDP) or ``GeneratedSubgoals`` (HECRL*).
        encoder: images -> slots.
        steps_per_subgoal: env steps each subgoal is tracked.
    """

    def __init__(self, source: nn.Module, encoder: nn.Module, steps_per_subgoal: int):
        super().__init__()
        if steps_per_subgoal < 1:
            raise ValueError(f"steps_per_subgoal={steps_per_subgoal} must be >= 1")
        self.source, self.encoder = source, encoder.eval()
        self.steps_per_subgoal, self.horizon = int(steps_per_subgoal), source.horizon
        self.in_keys = [keys.PIXELS, keys.GOAL_PIXELS, keys.EE_POS, keys.EE_VEL, IS_INIT, PLANNED, INDEX, COUNT, STAGE, GOAL, TARGET, STEP]
        self.out_keys = [PLANNED, SUBGOAL, INDEX, COUNT, STAGE, GOAL, TARGET, PLAN_SECONDS, STEP]

    def specs(self) -> dict:
        n, d = self.encoder.slot_shape
        long = dict(dtype=torch.int64)
        return {
            PLANNED: Unbounded((self.horizon, n, d)), SUBGOAL: Unbounded((n, d)), GOAL: Unbounded((n, d)),
            INDEX: Unbounded((1,), **long), COUNT: Unbounded((1,), **long), STAGE: Unbounded((1,), **long),
            PLAN_SECONDS: Unbounded((1,)), TARGET: Unbounded((n,)),
        }

    @torch.no_grad()
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        flat = flat_reader(tensordict)
        init = flat(IS_INIT).squeeze(-1)
        planned, goal, target = flat(PLANNED).clone(), flat(GOAL).clone(), flat(TARGET).clone()
        index, count, stage = flat(INDEX).clone(), flat(COUNT).clone(), flat(STAGE).clone()
        if init.any():
            goal[init] = self.encoder(flat(keys.GOAL_PIXELS)[init])
            index[init], count[init], stage[init] = self.horizon, 0, 0
        seconds = torch.zeros(len(init), 1, device=goal.device)
        need = index.squeeze(-1) >= self.horizon
        if need.any():
            rows = need.nonzero().squeeze(-1)
            began = synced_clock(goal.device)
            slots = self.encoder(flat(keys.PIXELS)[rows])
            planned[rows], target[rows] = self.source(slots, goal[rows], stage[rows].squeeze(-1), flat(keys.EE_POS)[rows], flat(keys.EE_VEL)[rows])
            seconds[rows] = synced_clock(goal.device) - began
            index[rows], count[rows], stage[rows] = 0, 0, stage[rows] + 1
        current = planned[torch.arange(len(index), device=index.device), index.squeeze(-1)]  # (B, N, d)
        dp_step = torch.where(count == 0, torch.full_like(count, NEVER), flat(STEP))  # a new subgoal: a new chunk
        count = count + 1
        advance = count >= self.steps_per_subgoal
        index, count = torch.where(advance, index + 1, index), torch.where(advance, torch.zeros_like(count), count)
        write_flat(tensordict, {PLANNED: planned, SUBGOAL: current, INDEX: index, COUNT: count, STAGE: stage, GOAL: goal,
                                TARGET: target, PLAN_SECONDS: seconds, STEP: dp_step})
        return tensordict


class HierarchicalPolicy(TensorDictSequential):
    """Subgoal scheduler (planner) -> diffusion-policy executor tracking the subgoal."""

    def __init__(self, scheduler: SubgoalScheduler, executor: ChunkExecutor):
        if executor.goal_key != SUBGOAL:
            raise ValueError(f"the executor must track the scheduler's subgoal: build it with goal_key={SUBGOAL}")
        super().__init__(scheduler, executor)
        self.scheduler, self.executor = scheduler, executor

    def primer(self) -> TensorDictPrimer:
        """The policy state of both levels as env specs (zeros at reset), for ``env.append_transform``."""
        specs = dict(self.executor.primer().primers.items(True, True)) | self.scheduler.specs()
        return TensorDictPrimer(specs, default_value=0.0, expand_specs=True)
