"""``ChunkExecutor``: the diffusion policy as a TorchRL policy that samples an action chunk towards a goal
and plays it one env step at a time.

Its state lives in the tensordict (declared by ``primer()``, a ``TensorDictPrimer`` to append to the env),
so it runs under ``env.rollout`` and TorchRL collectors, batched or not: the current chunk, the step
inside it and the goal slots. A new chunk is sampled at the first step of an episode (``is_init``, from
the env's ``InitTracker``) and whenever ``replan_every`` actions of the last one were played.
"""

from __future__ import annotations

import time

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.data import Unbounded
from torchrl.envs import TensorDictPrimer

from worlddp.envs import keys
from worlddp.modules.diffusion import DiffusionPolicy, policy_context
from worlddp.modules.state_encoders import SlotEncoder, encoder_keys


def synced_clock(device: torch.device) -> float:
    """``time.perf_counter()`` once the work queued on ``device`` is done (CUDA kernels run asynchronously)."""
    if device.type == "cuda":
        torch.cuda.synchronize(device)
    return time.perf_counter()


def flat_reader(tensordict: TensorDictBase):
    """``read(key)``: the entry with the tensordict's batch dims flattened, (*lead, ...) -> (B, ...)."""
    lead = len(tensordict.batch_size)

    def read(key) -> torch.Tensor:
        value = tensordict.get(key)
        return value.reshape(-1, *value.shape[lead:])

    return read


def write_flat(tensordict: TensorDictBase, values: dict) -> None:
    """Set (B, ...) values back with the tensordict's batch dims, (B, ...) -> (*lead, ...)."""
    for key, value in values.items():
        tensordict.set(key, value.reshape(*tensordict.batch_size, *value.shape[1:]))


CHUNK = ("dp", "chunk")  # (H, 5): the chunk being played
STEP = ("dp", "step")  # (1,): actions of it played so far
GOAL_SLOTS = ("dp", "goal_slots")  # (N, d): the goal the chunk was sampled for
IS_INIT = "is_init"


class ChunkExecutor(TensorDictModuleBase):
    """Args:
        policy: a trained ``DiffusionPolicy`` (sampled with its EMA weights).
        encoder: observations -> states (the OCE the policy was trained on, or its cache's encoder); it
            reads the keys ``encoder_keys`` names (images, or entity features).
        replan_every: actions played from each chunk before the next is sampled (<= the horizon).
        goal_key: where the goal slots come from. ``None``: the env's goal image, encoded at the
            first step of each episode; a key (e.g. a planner's current subgoal): read at each sampling.
        inference_steps: DDIM steps (default: the policy's).
        compile: sample through ``torch.compile`` of the denoiser.
    """

    def __init__(self, policy: DiffusionPolicy, encoder: SlotEncoder, replan_every: int | None = None, goal_key=None, inference_steps=None,
                 compile: bool = False):
        super().__init__()
        horizon = policy.cfg.horizon
        self.replan_every = horizon if replan_every is None else int(replan_every)
        if not 1 <= self.replan_every <= horizon:
            raise ValueError(f"replan_every={replan_every} must be in 1..{horizon} (the policy's horizon)")
        self.policy, self.encoder = policy.eval().compile_denoiser(compile), encoder.eval()
        self.goal_key, self.inference_steps = goal_key, inference_steps
        self.observation_key, self.goal_observation_key = encoder_keys(encoder)
        goal_in = [self.goal_observation_key] if goal_key is None else [goal_key]
        self.in_keys = [self.observation_key, keys.EE_POS, keys.EE_VEL, IS_INIT, CHUNK, STEP, GOAL_SLOTS, *goal_in]
        self.out_keys = ["action", CHUNK, STEP, GOAL_SLOTS]

    def primer(self) -> TensorDictPrimer:
        """The policy state as env specs (zeros at reset), for ``env.append_transform``."""
        n, d = self.encoder.slot_shape
        return TensorDictPrimer(
            {
                CHUNK: Unbounded((self.policy.cfg.horizon, 5)),
                STEP: Unbounded((1,), dtype=torch.int64),
                GOAL_SLOTS: Unbounded((n, d)),
            },
            default_value=0.0,
            expand_specs=True,
        )

    @torch.no_grad()
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        is_init = tensordict.get(IS_INIT)  # (*B, 1)
        goal = tensordict.get(GOAL_SLOTS)
        if self.goal_key is None:
            if is_init.any():
                fresh = self.encoder(tensordict.get(self.goal_observation_key))
                goal = torch.where(is_init[..., None], fresh, goal)
        else:
            goal = tensordict.get(self.goal_key)
        chunk, step = tensordict.get(CHUNK), tensordict.get(STEP)
        due = is_init | (step >= self.replan_every)  # (*B, 1)
        if due.any():
            lead = due.shape[:-1]
            context = policy_context(
                self.encoder(tensordict.get(self.observation_key)).reshape(-1, *goal.shape[-2:]), goal.reshape(-1, *goal.shape[-2:]),
                tensordict.get(keys.EE_POS).reshape(-1, 3), tensordict.get(keys.EE_VEL).reshape(-1, 3),
            )
            sampled = self.policy.sample(context, self.inference_steps).reshape(*lead, *chunk.shape[-2:])
            chunk = torch.where(due[..., None], sampled, chunk)
            step = torch.where(due, torch.zeros_like(step), step)
        index = step.clamp(max=chunk.shape[-2] - 1)[..., None].expand(*step.shape[:-1], 1, chunk.shape[-1])
        action = chunk.gather(-2, index).squeeze(-2).clamp(-1, 1)  # (*B, 5)
        tensordict.set("action", action)
        tensordict.set(CHUNK, chunk)
        tensordict.set(STEP, step + 1)
        tensordict.set(GOAL_SLOTS, goal)
        return tensordict
