"""``LatentEnv``: the world model as a TorchRL env that any sum-of-rewards planner can roll out.

State: the slot history ``(history, N, d)`` and the running maximum of the predicted contact
probabilities ``(O,)``; action: one latent action (a chunk of ``gap`` env steps), or, given the action
encoder, the raw chunk itself (``gap`` x 5 flattened, encoded inside the step: planners that optimise
raw actions, as DINO-WM, LeWM and WorldDP "w/o DP"); static observations:
the goal slots, the target-object mask over slots and the contact reference. One step is a
``TensorDictSequential``: cost before, CDiT step, contact update, cost after, reward. The reward
telescopes the terminal cost, r_t = C(s_{t-1}) - C(s_t), so ranking candidates by summed reward ranks
them by the cost of their last state (``worlddp.planning.cost``); with the cost's unexplained-motion
penalty P (``lambda_motion``), r_t = C(s_{t-1}) - C(s_t) - P(s_{t-1}, s_t), so the ranking adds the
moves' penalties to that cost. With ``running_cost`` (not in the paper) r_t = -C(s_t) (- P), so candidates
are ranked by the cost summed over every imagined frame: a plan that lets a held object go and imagines
taking it again later costs more than one that keeps it on its way. With ensemble ``members`` (more CDiTs
on the same latent actions; running cost only) each frame costs the largest cost that any of them
predicts for its move from the same start.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn as nn
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictSequential
from torchrl.data import Binary, Bounded, Composite, Unbounded
from torchrl.envs.model_based import ModelBasedEnvBase

from worlddp.modules.dynamics import ACTION_DIM, ActionEncoder, CDiT
from worlddp.planning.cost import ObjectCentricCost
from worlddp.planning.prior import LatentPrior

HISTORY = "slot_history"  # (H, N, d)
CONTACT_MAX = "contact_max"  # (O,): max over the imagined steps so far of the contact probabilities
GOAL = "goal_slots"  # (N, d)
TARGET_MASK = "target_mask"  # (N,): 1 for the slots the cost looks at
CONTACT_REF = "contact_ref"  # (O,): (multi-)hot over the target objects
COST = "cost"  # (1,): the cost of the current imagined state
_PREV_COST = "_prev_cost"  # (1,): intermediate of a step, not kept
_LATENT = "_latent_action"  # (A,): a raw chunk's latent action, intermediate of a step
_BEFORE = "_before"  # (N, d): the frame a move starts from, intermediate of a step
_PENALTY = "_motion_penalty"  # (1,): the move's unexplained-motion penalty, intermediate of a step
_START = "_start_history"  # (H, N, d): the history a move starts from, intermediate of a step (ensembles)
STATIC = (GOAL, TARGET_MASK, CONTACT_REF)


class _DynamicsStep(nn.Module):
    """history (..., H, N, d), latent action (..., A) -> history shifted by one predicted frame. With
    ``compile``, the CDiT step goes through ``torch.compile`` (compiled in the process that first calls
    it, so the env still pickles to collector workers); with ``bf16``, under bfloat16 autocast (the
    history it returns stays in the input's dtype)."""

    def __init__(self, dynamics: CDiT, gap: float, compile: bool = False, bf16: bool = False):
        super().__init__()
        self.dynamics, self.gap, self.compile, self.bf16 = dynamics, gap, compile, bf16
        self._compiled = None

    def __getstate__(self):
        return {**self.__dict__, "_compiled": None}

    def _rollout(self):
        if not self.compile:
            return self.dynamics.rollout
        if self._compiled is None:
            self._compiled = torch.compile(self.dynamics.rollout, dynamic=False)
        return self._compiled

    def forward(self, history: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        flat = history.reshape(-1, *history.shape[-3:])  # (B, H, N, d) for any leading batch
        gaps = torch.full((flat.shape[0], 1), self.gap, device=history.device)
        with torch.autocast(history.device.type, dtype=torch.bfloat16, enabled=self.bf16):
            nxt = self._rollout()(flat, action.reshape(-1, 1, action.shape[-1]), gaps)  # (B, 1, N, d)
        return torch.cat([flat[:, 1:], nxt.to(history.dtype)], dim=1).reshape(history.shape)


class _EncodeChunk(nn.Module):
    """Raw chunks (..., gap * 5), clipped to the action box, -> (..., A) latent actions."""

    def __init__(self, encoder: ActionEncoder, gap: int):
        super().__init__()
        self.encoder, self.gap = encoder, gap

    def forward(self, action: torch.Tensor) -> torch.Tensor:
        chunks = action.clamp(-1, 1).reshape(-1, self.gap, ACTION_DIM)  # (B, gap, 5)
        lengths = torch.full((chunks.shape[0],), self.gap, dtype=torch.long, device=action.device)
        return self.encoder(chunks, lengths).reshape(*action.shape[:-1], -1)


class _ContactUpdate(nn.Module):
    def __init__(self, cost: ObjectCentricCost):
        super().__init__()
        self.cost = cost

    def forward(self, history: torch.Tensor, contact_max: torch.Tensor) -> torch.Tensor:
        return torch.maximum(contact_max, self.cost.contact_probs(history[..., -1, :, :]))


class _LastFrameCost(nn.Module):
    def __init__(self, cost: ObjectCentricCost):
        super().__init__()
        self.cost = cost

    def forward(self, history, contact_max, goal, target_mask, contact_ref) -> torch.Tensor:
        return self.cost(history[..., -1, :, :], contact_max, goal, target_mask, contact_ref)


class _PessimisticCost(nn.Module):
    """The cost of an imagined frame under the least favourable model of an ensemble: the larger of the cost
    of the frame the env carries on (the main CDiT's) and that of each member's prediction of the same move
    from the same start. A plan the members do not agree on pays for the disagreement."""

    def __init__(self, cost: ObjectCentricCost, members: list[_DynamicsStep]):
        super().__init__()
        self.cost, self.members = cost, nn.ModuleList(members)

    def forward(self, start, latent, history, contact_max, goal, target_mask, contact_ref) -> torch.Tensor:
        frames = [history] + [member(start, latent) for member in self.members]  # each (..., H, N, d)
        costs = [self.cost(f[..., -1, :, :], contact_max, goal, target_mask, contact_ref) for f in frames]
        return torch.stack(costs).amax(0)  # (..., 1)


def _cost_module(cost: ObjectCentricCost, out_key: str) -> TensorDictModule:
    return TensorDictModule(_LastFrameCost(cost), in_keys=[HISTORY, CONTACT_MAX, *STATIC], out_keys=[out_key])


class _LastFrame(nn.Module):
    def forward(self, history: torch.Tensor) -> torch.Tensor:
        return history[..., -1, :, :]


class _MotionPenalty(nn.Module):
    def __init__(self, cost: ObjectCentricCost):
        super().__init__()
        self.cost = cost

    def forward(self, before: torch.Tensor, history: torch.Tensor) -> torch.Tensor:
        return self.cost.motion_penalty(before, history[..., -1, :, :])


class _Reward(nn.Module):
    """Cost before - cost after (- the move's penalty, when given)."""

    def forward(self, before: torch.Tensor, after: torch.Tensor, penalty: torch.Tensor | None = None) -> torch.Tensor:
        return before - after if penalty is None else before - after - penalty


class _RunningReward(nn.Module):
    """- the cost after the move (- the move's penalty, when given)."""

    def forward(self, after: torch.Tensor, penalty: torch.Tensor | None = None) -> torch.Tensor:
        return -after if penalty is None else -after - penalty


class LatentEnv(ModelBasedEnvBase):
    """The slot world model and the object-centric cost as a ``ModelBasedEnvBase`` with ``batch_size=()``
    (any input batch works).

    Args:
        dynamics: a trained ``CDiT``.
        num_objects: objects of the task (the contact reference's length).
        cost: the ``ObjectCentricCost`` (default: slot distance only).
        history: frames of slot history in the state.
        gap: env steps one latent action covers (the time-gap input of the CDiT).
        latent_dim: size of the latent action.
        action_encoder: when given, actions are raw chunks of ``gap`` steps (flattened), encoded in the step.
        object_tokens: the states are robot, background and object slots (False: patch tokens or one
            global embedding, whose cost targets every token).
        compile: run the CDiT step through ``torch.compile``.
        bf16: run the CDiT step under bfloat16 autocast.
        action_prior: where the latents of real action chunks of ``gap`` steps live; the action spec is
            then their box (``Bounded``) and the planners sample in units of their spread.
        running_cost: reward each step with minus the cost of its imagined frame, so that the return ranks
            candidates by the cost summed over all their frames (False: the paper's terminal cost).
        members: more CDiTs trained on the same latent actions (``dynamics.action_encoder_from``): each
            imagined frame then costs what the least favourable of them predicts for its move
            (``_PessimisticCost``; with ``running_cost`` only, so that every frame's cost is ranked).
        device: where the env's specs live (default: the CDiT's device).
    """

    def __init__(
        self,
        dynamics: CDiT,
        num_objects: int,
        cost: ObjectCentricCost | None = None,
        history: int = 1,
        gap: float = 25.0,
        latent_dim: int = 32,
        action_encoder: ActionEncoder | None = None,
        object_tokens: bool = True,
        compile: bool = False,
        bf16: bool = False,
        action_prior: LatentPrior | None = None,
        running_cost: bool = False,
        members: Sequence[CDiT] = (),
        device=None,
    ):
        if not 1 <= history <= dynamics.cfg.max_context:
            raise ValueError(f"history={history} must be in 1..{dynamics.cfg.max_context} (the CDiT's context)")
        if object_tokens and dynamics.cfg.num_slots != num_objects + 2:
            raise ValueError(
                f"the CDiT has {dynamics.cfg.num_slots} slots but the task has {num_objects} objects (+ robot, "
                "background)"
            )
        for member in members:
            shape = (member.cfg.num_slots, member.cfg.slot_dim, member.cfg.latent_dim)
            if shape != (dynamics.cfg.num_slots, dynamics.cfg.slot_dim, dynamics.cfg.latent_dim):
                raise ValueError(
                    f"an ensemble member's CDiT reads {shape} (slots, slot dim, latent action), the world model's "
                    f"{(dynamics.cfg.num_slots, dynamics.cfg.slot_dim, dynamics.cfg.latent_dim)}: members are "
                    "trained on the world model's own cache and latent actions"
                )
        if members and not running_cost:
            raise ValueError(
                "an ensemble's pessimistic cost is charged on every imagined frame: set planner.running_cost=true "
                "(or pass no ensemble_runs)"
            )
        cost = cost if cost is not None else ObjectCentricCost()
        if cost.uses_motion and not object_tokens:
            raise ValueError(
                "the unexplained-motion penalty moves object slots, but these states are not robot, background and "
                "object slots (patches?): set planner.lambda_motion=0"
            )
        steps, latent = ([] if running_cost else [_cost_module(cost, _PREV_COST)]), "action"
        if cost.uses_motion:
            steps.append(TensorDictModule(_LastFrame(), in_keys=[HISTORY], out_keys=[_BEFORE]))
        if action_encoder is not None:
            steps.append(
                TensorDictModule(_EncodeChunk(action_encoder, int(gap)), in_keys=["action"], out_keys=[_LATENT])
            )
            latent = _LATENT
        if members:
            steps.append(TensorDictModule(nn.Identity(), in_keys=[HISTORY], out_keys=[_START]))
        steps.append(
            TensorDictModule(
                _DynamicsStep(dynamics, float(gap), compile, bf16), in_keys=[HISTORY, latent], out_keys=[HISTORY]
            )
        )
        if cost.uses_contact:
            steps.append(TensorDictModule(_ContactUpdate(cost), in_keys=[HISTORY, CONTACT_MAX], out_keys=[CONTACT_MAX]))
        if members:
            pessimistic = _PessimisticCost(cost, [_DynamicsStep(m, float(gap), compile, bf16) for m in members])
            steps.append(
                TensorDictModule(pessimistic, in_keys=[_START, latent, HISTORY, CONTACT_MAX, *STATIC], out_keys=[COST])
            )
        else:
            steps.append(_cost_module(cost, COST))
        reward_in = [COST] if running_cost else [_PREV_COST, COST]
        if cost.uses_motion:
            steps.append(TensorDictModule(_MotionPenalty(cost), in_keys=[_BEFORE, HISTORY], out_keys=[_PENALTY]))
            reward_in.append(_PENALTY)
        reward = _RunningReward() if running_cost else _Reward()
        steps.append(TensorDictModule(reward, in_keys=reward_in, out_keys=["reward"]))
        if device is None:
            device = next((p.device for p in dynamics.parameters()), torch.device("cpu"))
        super().__init__(TensorDictSequential(*steps), device=device, batch_size=torch.Size([]))
        self.cost = cost
        if action_prior is not None and action_encoder is not None:
            raise ValueError(
                "a latent-action prior needs latent actions: the env takes raw chunks (action_encoder given)"
            )
        self.action_prior = None if action_prior is None else action_prior.to(self.device)
        n, d = dynamics.cfg.num_slots, dynamics.cfg.slot_dim
        self.observation_spec = Composite(
            {
                HISTORY: Unbounded((history, n, d)),
                CONTACT_MAX: Unbounded((num_objects,)),
                COST: Unbounded((1,)),
                GOAL: Unbounded((n, d)),
                TARGET_MASK: Unbounded((n,)),
                CONTACT_REF: Unbounded((num_objects,)),
            }
        )
        if self.action_prior is not None:
            self.action_spec = Bounded(self.action_prior.low, self.action_prior.high, (latent_dim,), device=self.device)
        elif action_encoder is not None:
            self.action_spec = Bounded(-1.0, 1.0, (int(gap) * ACTION_DIM,), device=self.device)  # the raw action box
        else:
            self.action_spec = Unbounded((latent_dim,))
        self.reward_spec = Unbounded((1,))
        flag = Binary(n=1, shape=(1,), dtype=torch.bool)
        self.full_done_spec = Composite(done=flag.clone(), terminated=flag.clone())

    def to(self, device) -> LatentEnv:
        super().to(device)
        if self.action_prior is not None:
            self.action_prior = self.action_prior.to(device)
        return self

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
        for key in STATIC:  # carried from step to step
            out.set(key, tensordict.get(key))
        if not self.cost.uses_contact:
            out.set(CONTACT_MAX, tensordict.get(CONTACT_MAX))
        out.update(self.full_done_spec.zero(tensordict.shape))
        return out


def planning_start(
    slots: torch.Tensor, goal: torch.Tensor, target_mask: torch.Tensor, contact_ref: torch.Tensor
) -> TensorDict:
    """The tensordict a planner starts from: current slots (B, H, N, d) and the goal description.
    The contact maximum starts at zero; ``cost`` is filled by the first imagined step."""
    batch = slots.shape[:-3]
    return TensorDict(
        {
            HISTORY: slots,
            CONTACT_MAX: torch.zeros(*batch, contact_ref.shape[-1], device=slots.device),
            COST: torch.zeros(*batch, 1, device=slots.device),
            GOAL: goal,
            TARGET_MASK: target_mask.float(),
            CONTACT_REF: contact_ref.float(),
        },
        batch_size=batch,
        device=slots.device,
    )
