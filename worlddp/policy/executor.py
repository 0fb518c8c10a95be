"""``ChunkExecutor``: the diffusion policy as a TorchRL policy that samples an action chunk towards a goal
and plays it one env step at a time.

Its state lives in the tensordict (declared by ``primer()``, a ``TensorDictPrimer`` to append to the env),
so it runs under ``env.rollout`` and TorchRL collectors, batched or not: the current chunk, the step
inside it and the goal slots. A new chunk is sampled at the first step of an episode (``is_init``, from
the env's ``InitTracker``), whenever ``replan_every`` actions of the last one were played and, inside the
hierarchical policy, when the high level starts a new subgoal.

Alone, it encodes the observations itself (the current frame and, at the first step, the goal, in one
call); inside the hierarchical policy it reads the states the policy's ``ObservationEncoder`` wrote
(``read_observed``), so that a frame is encoded once per step for both levels.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.data import Unbounded
from torchrl.envs import TensorDictPrimer

from worlddp.data import keys as dk
from worlddp.envs import keys
from worlddp.modules.diffusion import DiffusionPolicy, policy_context
from worlddp.modules.state_encoders import StateEncoder, encoder_keys
from worlddp.policy.keys import (
    CHUNK,
    GOAL_SLOTS,
    IS_INIT,
    OBSERVED,
    OBSERVED_GOAL,
    STEP,
)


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

    def __init__(
        self,
        policy: DiffusionPolicy,
        encoder: StateEncoder,
        replan_every: int | None = None,
        goal_key=None,
        inference_steps=None,
        compile: bool = False,
    ):
        super().__init__()
        horizon = policy.cfg.horizon
        self.replan_every = horizon if replan_every is None else int(replan_every)
        if not 1 <= self.replan_every <= horizon:
            raise ValueError(f"replan_every={replan_every} must be in 1..{horizon} (the policy's horizon)")
        self.policy, self.encoder = policy.eval().compile_denoiser(compile), encoder.eval()
        self.goal_key, self.inference_steps = goal_key, inference_steps
        self.observation_key, self.goal_observation_key = encoder_keys(encoder)
        self.resample_key = None  # a flag another module raises to ask for a new chunk (read_observed)
        self._set_keys()

    def _set_keys(self) -> None:
        goal_in = [self.goal_observation_key] if self.goal_key is None else [self.goal_key]
        signal = [] if self.resample_key is None else [self.resample_key]
        self.in_keys = [
            self.observation_key,
            keys.EE_POS,
            keys.EE_VEL,
            IS_INIT,
            CHUNK,
            STEP,
            GOAL_SLOTS,
            *goal_in,
            *signal,
        ]
        self.out_keys = [dk.ACTION, CHUNK, STEP, GOAL_SLOTS]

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

    def read_observed(self, resample_key) -> None:
        """Read the current (and goal) states an ``ObservationEncoder`` before it wrote at ``OBSERVED`` (and
        ``OBSERVED_GOAL``) instead of encoding, and sample a new chunk where ``resample_key`` is True."""
        self.observation_key, self.goal_observation_key, self.resample_key = OBSERVED, OBSERVED_GOAL, resample_key
        self._set_keys()

    @property
    def encodes(self) -> bool:
        """Whether it encodes its observations itself (alone) or reads them (``read_observed``)."""
        return self.observation_key != OBSERVED

    def needs_observation(self, flat) -> torch.Tensor:
        """(B,) bool of flattened rows: where a chunk is due this step by the executor's own clock (a new
        episode, ``replan_every`` actions played); the level above asks for the others and observes then."""
        return (flat(IS_INIT) | (flat(STEP) >= self.replan_every)).squeeze(-1)

    def due(self, tensordict: TensorDictBase) -> torch.Tensor:
        """(*B, 1) bool: where a new chunk is sampled this step (and so the current state is needed)."""
        due = tensordict.get(IS_INIT) | (tensordict.get(STEP) >= self.replan_every)
        return due if self.resample_key is None else due | tensordict.get(self.resample_key)

    def _states(self, tensordict: TensorDictBase, is_init: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        """(current states (*B, N, d), the goal's at an episode's first step, else None), read or encoded."""
        current = tensordict.get(self.observation_key)
        if not self.encodes:
            return current, tensordict.get(self.goal_observation_key)
        if self.goal_key is not None or not is_init.any():
            return self.encoder(current), None
        return self.encoder(torch.stack([current, tensordict.get(self.goal_observation_key)])).unbind(
            0
        )  # both frames, one call

    @torch.no_grad()
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        is_init = tensordict.get(IS_INIT)  # (*B, 1)
        goal, chunk, step = tensordict.get(GOAL_SLOTS), tensordict.get(CHUNK), tensordict.get(STEP)
        due = self.due(tensordict)  # (*B, 1)
        if self.goal_key is not None:
            goal = tensordict.get(self.goal_key)
        if due.any():
            current, fresh_goal = self._states(tensordict, is_init)
            if self.goal_key is None and is_init.any():
                goal = torch.where(is_init[..., None], fresh_goal, goal)
            lead = due.shape[:-1]
            context = policy_context(
                current.reshape(-1, *goal.shape[-2:]),
                goal.reshape(-1, *goal.shape[-2:]),
                tensordict.get(keys.EE_POS).reshape(-1, 3),
                tensordict.get(keys.EE_VEL).reshape(-1, 3),
            )
            sampled = self.policy.sample(context, self.inference_steps).reshape(*lead, *chunk.shape[-2:])
            chunk = torch.where(due[..., None], sampled, chunk)
            step = torch.where(due, torch.zeros_like(step), step)
        index = step.clamp(max=chunk.shape[-2] - 1)[..., None].expand(*step.shape[:-1], 1, chunk.shape[-1])
        action = chunk.gather(-2, index).squeeze(-2).clamp(-1, 1)  # (*B, 5)
        tensordict.set(dk.ACTION, action)
        tensordict.set(CHUNK, chunk)
        tensordict.set(STEP, step + 1)
        tensordict.set(GOAL_SLOTS, goal)
        return tensordict
