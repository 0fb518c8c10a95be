"""``LatentEnv``: the world model as a TorchRL env that any sum-of-rewards planner can roll out.

State: the slot history ``(history, N, d)``; action: one latent action (a chunk of ``gap`` env steps);
static observations: the goal slots, the target-object mask over slots and the contact reference. The
reward telescopes a terminal cost, r_t = C(s_{t-1}) - C(s_t), so ranking candidates by summed reward
ranks them by the cost of their last state. The cost here is the object-slot distance to the goal
(the contact term joins with the planner issue).
"""

from __future__ import annotations

import torch
import torch.nn as nn
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule
from torchrl.data import Binary, Composite, Unbounded
from torchrl.envs.model_based import ModelBasedEnvBase

from worlddp.modules.dynamics import CDiT

HISTORY = "slot_history"  # (H, N, d)
GOAL = "goal_slots"  # (N, d)
TARGET_MASK = "target_mask"  # (N,): 1 for the slots the cost looks at
CONTACT_REF = "contact_ref"  # (O,): one-hot over objects


def object_slot_cost(slots: torch.Tensor, goal: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean squared distance of the masked slots to the goal's: (..., N, d) -> (..., 1)."""
    per_slot = (slots - goal).pow(2).mean(-1)  # (..., N)
    return ((per_slot * mask).sum(-1) / mask.sum(-1).clamp(min=1)).unsqueeze(-1)


class _LatentStep(nn.Module):
    def __init__(self, dynamics: CDiT, gap: float):
        super().__init__()
        self.dynamics, self.gap = dynamics, gap

    def forward(self, history, action, goal, mask):
        flat = history.reshape(-1, *history.shape[-3:])  # (B, H, N, d) for any leading batch
        gaps = torch.full((flat.shape[0], 1), self.gap, device=history.device)
        nxt = self.dynamics.rollout(flat, action.reshape(-1, 1, action.shape[-1]), gaps)  # (B, 1, N, d)
        new_history = torch.cat([flat[:, 1:], nxt], dim=1).reshape(history.shape)
        before = object_slot_cost(history[..., -1, :, :], goal, mask)
        after = object_slot_cost(new_history[..., -1, :, :], goal, mask)
        return new_history, before - after


class LatentEnv(ModelBasedEnvBase):
    """The slot world model as a ``ModelBasedEnvBase`` with ``batch_size=()`` (any input batch works).

    Args:
        dynamics: a trained ``CDiT``.
        num_objects: objects of the task (the contact reference's length).
        history: frames of slot history in the state.
        gap: env steps one latent action covers (the time-gap input of the CDiT).
        latent_dim: size of the latent action.
    """

    def __init__(self, dynamics: CDiT, num_objects: int, history: int = 1, gap: float = 25.0, latent_dim: int = 32, device="cpu"):
        if not 1 <= history <= dynamics.cfg.max_context:
            raise ValueError(f"history={history} must be in 1..{dynamics.cfg.max_context} (the CDiT's context)")
        world_model = TensorDictModule(
            _LatentStep(dynamics, float(gap)), in_keys=[HISTORY, "action", GOAL, TARGET_MASK], out_keys=[HISTORY, "reward"]
        )
        super().__init__(world_model, device=device, batch_size=torch.Size([]))
        n, d = dynamics.cfg.num_slots, dynamics.cfg.slot_dim
        self.observation_spec = Composite(
            {
                HISTORY: Unbounded((history, n, d)),
                GOAL: Unbounded((n, d)),
                TARGET_MASK: Unbounded((n,)),
                CONTACT_REF: Unbounded((num_objects,)),
            }
        )
        self.action_spec = Unbounded((latent_dim,))
        self.reward_spec = Unbounded((1,))
        flag = Binary(n=1, shape=(1,), dtype=torch.bool)
        self.full_done_spec = Composite(done=flag.clone(), terminated=flag.clone())

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        """The given observations (a planning start), or zeros of the specs' shapes."""
        shape = tensordict.shape if tensordict is not None else self.batch_size
        out = self.observation_spec.zero(shape)
        if tensordict is not None:
            out.update(tensordict.select(*self.observation_spec.keys(), strict=False))
        out.update(self.full_done_spec.zero(shape))
        return out

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        out = super()._step(tensordict)
        for key in (GOAL, TARGET_MASK, CONTACT_REF):  # static: carried from step to step
            out.set(key, tensordict.get(key))
        out.update(self.full_done_spec.zero(tensordict.shape))
        return out


def planning_start(slots: torch.Tensor, goal: torch.Tensor, target_mask: torch.Tensor, contact_ref: torch.Tensor) -> TensorDict:
    """The tensordict a planner starts from: current slots (B, H, N, d) and the goal description."""
    return TensorDict(
        {HISTORY: slots, GOAL: goal, TARGET_MASK: target_mask.float(), CONTACT_REF: contact_ref.float()},
        batch_size=slots.shape[:-3],
    )
