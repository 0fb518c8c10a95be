"""Sampling planners over a latent env: the particle filter of the paper, and CEM and MPPI that also
return their plan and its imagined states.

All three are ``torchrl.modules.MPCPlannerBase`` subclasses with the constructor vocabulary of TorchRL's
``CEMPlanner`` (``planning_horizon``, ``optim_steps``, ``num_candidates``, ``top_k``, ``reward_key``,
``action_key``). Each optimisation step rolls all candidates out as one batch through ``env.rollout``
and ranks them by summed reward (rewards after a ``done`` are masked, as TorchRL's planners do). A call
writes the first action and, beside it, the whole latent action sequence (``plan``), the imagined frames
it leads to (``subgoals``, the last frame of the state history after each step) and its terminal cost.

On an env with an ``action_prior`` (``worlddp.planning.prior.LatentPrior``: where the latents of real
action chunks live) the search starts at the prior's mean and samples in units of its per-dimension
spread; every candidate is projected onto the env's action spec (the prior's box). On any other env
the planners start at zero with unit spread, as TorchRL's.
"""

from __future__ import annotations

import math

import torch
from tensordict import NestedKey, TensorDictBase
from torchrl.envs import EnvBase
from torchrl.modules import MPCPlannerBase
from torchrl.modules.planners.common import _mask_post_done_reward, _planning_done_keys

from worlddp.planning.latent_env import COST, HISTORY

PLAN = "plan"  # (T, A): the chosen latent action sequence
SUBGOALS = "subgoals"  # (T, N, d): the imagined frame after each of its steps
PLAN_COST = "plan_cost"  # (1,): the cost of its last imagined frame
INIT_MEANS = "init_means"  # (M, T, A): optional particle-filter seeds (worlddp.planning.seeds)
PARTICLES = "particles"  # (M, T, A): the particle filter's final particles, best first


def take(x: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """Candidates of x (*B, K, ...) at index (*B, k) -> (*B, k, ...)."""
    lead = index.dim()
    return x.gather(
        lead - 1, index.reshape(*index.shape, *[1] * (x.dim() - lead)).expand(*index.shape, *x.shape[lead:])
    )


class _ActionSequence:
    """Policy for ``env.rollout`` that writes step t of precomputed actions (..., T, A) at ``action_key``."""

    def __init__(self, actions: torch.Tensor, action_key: NestedKey):
        self.actions, self.action_key, self.t = actions, action_key, 0

    def __call__(self, tensordict: TensorDictBase) -> TensorDictBase:
        tensordict.set(self.action_key, self.actions[..., self.t, :])
        self.t += 1
        return tensordict


class SamplingPlanner(MPCPlannerBase):
    """Shared machinery: batched candidate evaluation and the plan / subgoal / cost outputs."""

    def __init__(
        self,
        env: EnvBase,
        planning_horizon: int,
        optim_steps: int,
        num_candidates: int,
        top_k: int,
        reward_key: NestedKey = ("next", "reward"),
        action_key: NestedKey = "action",
        real_latents: bool = False,
    ):
        """``real_latents``: every candidate's latents are replaced by the nearest latents of real play chunks
        (the env's ``action_prior``), so the search only combines motions that play made."""
        if not 1 <= top_k <= num_candidates:
            raise ValueError(f"top_k={top_k} must be in 1..num_candidates={num_candidates}")
        if planning_horizon < 1 or optim_steps < 1:
            raise ValueError(f"planning_horizon={planning_horizon} and optim_steps={optim_steps} must be >= 1")
        if real_latents and getattr(env, "action_prior", None) is None:
            raise ValueError(
                "real_latents: the env has no latent prior of real play chunks to snap to (planner.prior=true)"
            )
        super().__init__(env=env, action_key=action_key)
        self.real_latents = real_latents
        self.env_keys = list(self.in_keys)
        self.out_keys = [*self.out_keys, PLAN, SUBGOALS, PLAN_COST]
        self.planning_horizon, self.optim_steps = planning_horizon, optim_steps
        self.num_candidates, self.top_k, self.reward_key = num_candidates, top_k, reward_key

    def evaluate(self, start: TensorDictBase, actions: torch.Tensor) -> tuple[torch.Tensor, TensorDictBase]:
        """Roll out candidates (*B, K, T, A) from ``start`` (*B) in one batch: (returns (*B, K), rollout (*B, K, T))."""
        k = actions.shape[-3]
        expanded = start.select(*self.env_keys).unsqueeze(-1).expand(*start.batch_size, k).clone()
        rollout = self.env.rollout(
            max_steps=self.planning_horizon,
            policy=_ActionSequence(actions, self.action_key),
            auto_reset=False,
            tensordict=expanded,
            break_when_any_done=False,
        )
        rewards = _mask_post_done_reward(
            rollout, self.reward_key, _planning_done_keys(self.env), time_dim=-2
        )  # (*B, K, T, 1)
        return rewards.sum(-2).squeeze(-1), rollout

    def prior_moments(self, shape: tuple[int, ...]) -> tuple[torch.Tensor, torch.Tensor]:
        """The search's starting mean and spread, each of ``shape`` (..., A): the env's latent prior, or 0 and 1."""
        prior = getattr(self.env, "action_prior", None)
        if prior is None:
            return torch.zeros(shape, device=self.env.device), torch.ones(shape, device=self.env.device)
        return prior.mean.expand(shape).clone(), prior.std.expand(shape).clone()

    def constrain(self, candidates: torch.Tensor) -> torch.Tensor:
        """Candidates (..., A) projected onto the env's action spec (and snapped to real latents)."""
        candidates = self.action_spec.project(candidates)
        return self.env.action_prior.snap(candidates) if self.real_latents else candidates

    def search(self, tensordict: TensorDictBase) -> dict[str, torch.Tensor]:
        """The optimisation; returns the outputs of ``_chosen`` (and any planner-specific extras)."""
        raise NotImplementedError

    def planning(self, tensordict: TensorDictBase) -> torch.Tensor:
        return self._search(tensordict)[PLAN][..., 0, :]

    def _search(self, tensordict: TensorDictBase) -> dict[str, torch.Tensor]:
        with torch.no_grad():
            return self.search(tensordict)

    def forward(
        self, tensordict: TensorDictBase, tensordict_out: TensorDictBase | None = None, **kwargs
    ) -> TensorDictBase:
        outputs = self._search(tensordict)
        tensordict_out = tensordict if tensordict_out is None else tensordict_out
        tensordict_out.set(self.action_key, self.action_spec.project(outputs[PLAN][..., 0, :]))
        for key, value in outputs.items():
            tensordict_out.set(key, value)
        return tensordict_out

    @staticmethod
    def _chosen(returns: torch.Tensor, actions: torch.Tensor, rollout: TensorDictBase) -> dict[str, torch.Tensor]:
        """Plan of the highest-return candidate of ``actions`` (*B, K, T, A), and its subgoals and terminal cost
        where the env provides them (``slot_history`` and ``cost``: the ``LatentEnv``)."""
        best = returns.argmax(-1, keepdim=True)  # (*B, 1)

        def pick(x: torch.Tensor) -> torch.Tensor:  # (*B, K, ...) -> (*B, ...)
            return take(x, best).squeeze(best.dim() - 1)

        chosen = {PLAN: pick(actions)}
        imagined = rollout.get("next").keys()
        if HISTORY in imagined:  # a latent env of slot histories: its imagined frames are the subgoals
            chosen[SUBGOALS] = pick(rollout["next", HISTORY][..., -1, :, :])  # (*B, T, N, d)
        if COST in imagined:
            chosen[PLAN_COST] = pick(rollout["next", COST][..., -1, :])  # (*B, 1)
        return chosen


class ParticleFilterPlanner(SamplingPlanner):
    """The paper's particle filter (Algorithm 1), batched: ``num_candidates`` (Q) latent action sequences
    are sampled around ``top_k`` (M) particle means with standard deviation ``sigma`` (in units of the
    latent prior's spread on an env with one), the top M become the next means (no Gaussian refit, so
    distinct modes survive), and after ``optim_steps`` (L) the best particle is the plan. Means start
    from the seeds at ``init_means_key`` (M', T, A) when the input has them, else from the prior's mean
    (zero without one). With ``keep_means`` the current means are candidates too, so the best cost
    never rises from one step to the next (the paper's pseudo-code resamples them all).
    """

    def __init__(
        self,
        env: EnvBase,
        planning_horizon: int,
        optim_steps: int,
        num_candidates: int,
        top_k: int,
        sigma: float = 1.0,
        keep_means: bool = True,
        init_means_key: NestedKey = INIT_MEANS,
        anneal: float = 0.1,
        **kwargs,
    ):
        """``anneal``: the last iteration's sigma as a fraction of the first, geometric in between (1: the
        paper's constant sigma). ``kwargs``: ``reward_key`` and ``action_key``, as TorchRL's planners."""
        super().__init__(env, planning_horizon, optim_steps, num_candidates, top_k, **kwargs)
        if not (math.isfinite(sigma) and sigma > 0):
            raise ValueError(f"sigma={sigma} must be a positive finite number (the particles' sampling std)")
        if not 0 < anneal <= 1:
            raise ValueError(
                f"anneal={anneal} must be in (0, 1]: the last iteration's sigma as a fraction of the first"
            )
        self.sigma, self.keep_means, self.init_means_key, self.anneal = (
            float(sigma),
            keep_means,
            init_means_key,
            float(anneal),
        )
        self.in_keys = [*self.in_keys, init_means_key]
        self.out_keys = [*self.out_keys, PARTICLES]

    def initial_means(self, tensordict: TensorDictBase) -> torch.Tensor:
        seeds = tensordict.get(self.init_means_key, None)
        if seeds is not None:
            if seeds.shape[-2:] != (self.planning_horizon, *self.action_spec.shape):
                raise ValueError(
                    f"{self.init_means_key}: seeds of shape {tuple(seeds.shape)} do not match (..., M, "
                    f"T={self.planning_horizon}, "
                    f"A={self.action_spec.shape[-1]})"
                )
            return seeds
        return self.prior_moments((*tensordict.batch_size, 1, self.planning_horizon, *self.action_spec.shape))[0]

    def search(self, tensordict):
        means = self.initial_means(tensordict)  # (*B, M', T, A)
        spread = self.sigma * self.prior_moments(self.action_spec.shape)[1]  # (A,)
        decay = self.anneal ** (1 / max(1, self.optim_steps - 1))
        for step in range(self.optim_steps):
            owner = torch.arange(self.num_candidates, device=means.device) % means.shape[-3]  # candidate -> its mean
            candidates = means[..., owner, :, :] + spread * decay**step * torch.randn(
                *means.shape[:-3], self.num_candidates, *means.shape[-2:], device=means.device
            )  # (*B, Q, T, A)
            if self.keep_means:
                m = min(means.shape[-3], self.num_candidates)
                candidates[..., :m, :, :] = means[..., :m, :, :]
            candidates = self.constrain(candidates)
            returns, rollout = self.evaluate(tensordict, candidates)
            top = returns.topk(self.top_k, dim=-1).indices  # (*B, M), best first
            means = take(candidates, top)
        return self._chosen(returns, candidates, rollout) | {PARTICLES: means}


class CEMPlanner(SamplingPlanner):
    """The cross-entropy method as ``torchrl.modules.CEMPlanner`` (elite mean/std refit; on an env without
    a latent prior exactly TorchRL's: zero mean, unit std, the same random draws for the same seed),
    returning the final mean as the plan. One extra rollout of that mean gives its subgoals and cost."""

    def __init__(self, env, planning_horizon, optim_steps, num_candidates, top_k, **kwargs):
        if top_k < 2:
            raise ValueError(
                f"top_k={top_k}: {type(self).__name__} refits a std to its elites and needs at least 2 (one elite's "
                "std is NaN)"
            )
        super().__init__(env, planning_horizon, optim_steps, num_candidates, top_k, **kwargs)

    def search(self, tensordict):
        shape = (*tensordict.batch_size, 1, self.planning_horizon, *self.action_spec.shape)
        mean, std = self.prior_moments(shape)
        for _ in range(self.optim_steps):
            candidates = mean + std * torch.randn(*shape[:-3], self.num_candidates, *shape[-2:], device=mean.device)
            candidates = self.constrain(candidates)
            returns, _ = self.evaluate(tensordict, candidates)
            mean, std = self.refit(returns, candidates, returns.topk(self.top_k, dim=-1).indices)
        mean = self.constrain(mean)  # a mean of real latents is not one (inside the box, projecting changes nothing)
        returns, rollout = self.evaluate(tensordict, mean)
        return self._chosen(returns, mean, rollout)

    def refit(self, returns, candidates, top) -> tuple[torch.Tensor, torch.Tensor]:
        """New mean and std (*B, 1, T, A) from the candidates at the top-k indices ``top`` (*B, k)."""
        elites = take(candidates, top)
        return elites.mean(-3, keepdim=True), elites.std(-3, keepdim=True)


class MPPIPlanner(CEMPlanner):
    """MPPI as ``torchrl.modules.MPPIPlanner`` with the return as advantage: the top-k candidates are
    averaged with weights exp(temperature * advantage) for the new mean and std. With ``standardize``
    (default) the advantage is the elites' return standardised over the elites, so the temperature does
    not depend on the scale of the reward (TorchRL's: the raw return, ``standardize=False``)."""

    def __init__(
        self,
        env,
        planning_horizon,
        optim_steps,
        num_candidates,
        top_k,
        temperature: float = 0.5,
        standardize: bool = True,
        **kwargs,
    ):
        super().__init__(env, planning_horizon, optim_steps, num_candidates, top_k, **kwargs)
        self.temperature, self.standardize = float(temperature), standardize

    def refit(self, returns, candidates, top):
        elites = take(candidates, top)
        advantage = returns.gather(-1, top)  # (*B, k)
        if self.standardize:
            advantage = (advantage - advantage.mean(-1, keepdim=True)) / advantage.std(-1, keepdim=True).clamp(
                min=1e-12
            )
        logits = self.temperature * advantage
        weights = torch.softmax(logits, dim=-1)[..., None, None]  # (*B, k, 1, 1)
        mean = (weights * elites).sum(-3, keepdim=True)
        std = (weights * (elites - mean).pow(2)).sum(-3, keepdim=True).sqrt()
        return mean, std
