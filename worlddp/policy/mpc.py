"""``RecedingChunkMPC``: flat model-predictive control over raw action chunks, as one TorchRL policy.

The planner optimises ``horizon`` chunks of ``chunk`` raw env actions on a latent env whose actions are
raw chunks (``make_latent_env(..., raw_actions=encoder)``); the first ``execute`` chunks of the best plan
are played open loop, then it replans from a fresh observation. With ``budget`` chunks in all, the
horizon shrinks to what is left and, once spent, the arm holds still (a zero action: OGBench's actions
are deltas). This is DINO-WM's and LeWM's control loop in the WorldDP paper's appendix (chunks of 25,
2 executed per optimisation, 4 / 12 / 8 chunks per task) and WorldDP "w/o DP" (no budget: replan until
the episode ends). State lives in the tensordict (``primer()``).
"""

from __future__ import annotations

import torch
import torch.nn as nn
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.data import Unbounded
from torchrl.envs import TensorDictPrimer

from worlddp.envs import keys
from worlddp.modules.dynamics import ACTION_DIM
from worlddp.modules.state_encoders import encoder_keys
from worlddp.planning import (
    INIT_MEANS,
    PLAN,
    SamplingPlanner,
    planning_start,
    select_targets,
)
from worlddp.planning.seeds import KeypointSeeds
from worlddp.policy.flat import flat_reader, synced_clock, write_flat
from worlddp.policy.keys import IS_INIT, PLAN_SECONDS

ACTIONS = ("mpc", "actions")  # (horizon * chunk, 5): the raw actions of the current plan
STEP = ("mpc", "step")  # (1,): actions of it played
LIMIT = ("mpc", "limit")  # (1,): actions of it to play before the next plan
CHUNKS = ("mpc", "chunks")  # (1,): chunks played or scheduled this episode
GOAL = ("mpc", "goal")  # (N, d): the goal state, encoded at the first step


class RecedingChunkMPC(TensorDictModuleBase):
    """Args:
    planner: a ``SamplingPlanner`` on a raw-chunk latent env (actions of size ``chunk`` x 5).
    encoder: images -> states (slots, patches, or LeWM's embedding).
    target: the cost's target (``select_targets``; "image" for states without object slots).
    execute: chunks played from each plan (<= the planner's horizon).
    budget: chunks in all per episode (None: replan until the episode ends).
    seeds: optional keypoint seeds (the particle filter), used as raw chunks.
    num_objects: the task's objects (the contact reference's size).
    """

    def __init__(
        self,
        planner: SamplingPlanner,
        encoder: nn.Module,
        target="all",
        execute: int = 2,
        budget: int | None = None,
        seeds: KeypointSeeds | None = None,
        num_objects: int | None = None,
    ):
        super().__init__()
        self.horizon = planner.planning_horizon
        self.chunk = planner.action_spec.shape[-1] // ACTION_DIM
        if not 1 <= execute <= self.horizon:
            raise ValueError(f"execute={execute} chunks per plan must be in 1..{self.horizon} (the planning horizon)")
        if budget is not None and budget < 1:
            raise ValueError(f"budget={budget} chunks must be >= 1 (or null: no budget)")
        if seeds is not None and seeds.gap != self.chunk:
            raise ValueError(f"the seeds make chunks of {seeds.gap} steps but the planner's are {self.chunk}")
        self.planner, self.encoder, self.seeds = planner, encoder.eval(), seeds
        self.target, self.execute, self.budget, self.num_objects = target, int(execute), budget, num_objects
        self.observation_key, self.goal_observation_key = encoder_keys(encoder)
        self.in_keys = [
            self.observation_key,
            self.goal_observation_key,
            keys.EE_POS,
            IS_INIT,
            ACTIONS,
            STEP,
            LIMIT,
            CHUNKS,
            GOAL,
        ]
        self.out_keys = ["action", ACTIONS, STEP, LIMIT, CHUNKS, GOAL, PLAN_SECONDS]

    def primer(self) -> TensorDictPrimer:
        n, d = self.encoder.slot_shape
        long = dict(dtype=torch.int64)
        specs = {
            ACTIONS: Unbounded((self.horizon * self.chunk, ACTION_DIM)),
            STEP: Unbounded((1,), **long),
            LIMIT: Unbounded((1,), **long),
            CHUNKS: Unbounded((1,), **long),
            GOAL: Unbounded((n, d)),
            PLAN_SECONDS: Unbounded((1,)),
        }
        return TensorDictPrimer(specs, default_value=0.0, expand_specs=True)

    def _plan(self, observation: torch.Tensor, goal: torch.Tensor, ee_pos: torch.Tensor, horizon: int) -> torch.Tensor:
        """(horizon * chunk, 5) raw actions towards ``goal`` (N, d) from one observation."""
        slots = self.encoder(observation[None])  # (1, N, d)
        mask, ref = select_targets(slots, goal[None], self.target, self.num_objects)
        start = planning_start(slots[:, None], goal[None], mask, ref)
        if self.seeds is not None:
            raw = self.seeds.raw_chunks(ee_pos[None], slots)[:, :, :horizon]  # (1, M, horizon, chunk, 5)
            start.set(INIT_MEANS, raw.flatten(-2))
        self.planner.planning_horizon = horizon
        try:
            plan = self.planner(start)[PLAN][0]  # (horizon, chunk * 5)
        finally:
            self.planner.planning_horizon = self.horizon
        return plan.reshape(-1, ACTION_DIM).clamp(-1, 1)

    @torch.no_grad()
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        flat = flat_reader(tensordict)
        init = flat(IS_INIT).squeeze(-1)
        actions, goal = flat(ACTIONS).clone(), flat(GOAL).clone()
        step, limit, chunks = flat(STEP).clone(), flat(LIMIT).clone(), flat(CHUNKS).clone()
        if init.any():
            goal[init] = self.encoder(flat(self.goal_observation_key)[init])
            step[init], limit[init], chunks[init] = 0, 0, 0
        seconds = torch.zeros(len(init), 1, device=goal.device)
        left = torch.full_like(chunks, self.horizon) if self.budget is None else self.budget - chunks
        for i in ((step >= limit) & (left > 0)).squeeze(-1).nonzero().squeeze(-1).tolist():
            horizon = min(self.horizon, int(left[i]))
            began = synced_clock(goal.device)
            plan = self._plan(flat(self.observation_key)[i], goal[i], flat(keys.EE_POS)[i], horizon)
            seconds[i] = synced_clock(goal.device) - began
            actions[i] = 0.0
            actions[i, : len(plan)] = plan
            played = min(self.execute, horizon)
            step[i], limit[i], chunks[i] = 0, played * self.chunk, chunks[i] + played
        index = step.clamp(max=actions.shape[1] - 1)[..., None].expand(-1, 1, ACTION_DIM)
        action = torch.where(
            step < limit, actions.gather(1, index).squeeze(1), torch.zeros(len(step), ACTION_DIM, device=actions.device)
        )  # hold when spent
        write_flat(
            tensordict,
            {
                "action": action,
                ACTIONS: actions,
                STEP: step + 1,
                LIMIT: limit,
                CHUNKS: chunks,
                GOAL: goal,
                PLAN_SECONDS: seconds,
            },
        )
        return tensordict
