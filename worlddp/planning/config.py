"""Planner configuration (the ``conf/planner/*.yaml`` groups) and the factories that build the latent
env, the planner and its seeds from it."""

from __future__ import annotations

from dataclasses import dataclass, fields

from omegaconf import DictConfig, OmegaConf

from worlddp.modules.dynamics import ActionEncoder, CDiT
from worlddp.planning.cost import ObjectCentricCost
from worlddp.planning.latent_env import LatentEnv
from worlddp.planning.planners import (
    CEMPlanner,
    MPPIPlanner,
    ParticleFilterPlanner,
    SamplingPlanner,
)
from worlddp.planning.seeds import KeypointSeeds

PLANNERS = ("pf", "cem", "mppi")


@dataclass(frozen=True)
class PlannerConfig:
    """One planner's settings. Defaults: the paper's particle filter for Cube-Single (T=3, Q=600,
    sigma=1.0, M=10, L=20, lambda_plan=0.1). ``gap`` (env steps per latent action) is ours: the paper
    does not state it. CEM and MPPI read the same budget (T, Q, top-k = M, L) and ignore ``sigma``."""

    name: str = "pf"
    planning_horizon: int = 3  # T
    num_candidates: int = 600  # Q
    sigma: float = 1.0  # PF sampling std around each particle
    top_k: int = 10  # M
    optim_steps: int = 20  # L
    lambda_plan: float = 0.1  # weight of the contact cross-entropy
    gap: int = 30
    history: int = 1  # frames of slot history in the latent state
    keep_means: bool = True  # PF: the particles are candidates of the next step too
    seeds: bool = True  # PF: keypoint seeds through the action encoder (else zero means)
    temperature: float = 1.0  # MPPI
    compile: bool = False  # torch.compile the CDiT step of the latent env
    bf16: bool = False  # bfloat16 autocast of the CDiT step

    def __post_init__(self):
        if self.name not in PLANNERS:
            raise ValueError(f"planner name={self.name!r} is not one of {PLANNERS}")
        if not 1 <= self.top_k <= self.num_candidates:
            raise ValueError(f"planner top_k={self.top_k} must be in 1..num_candidates={self.num_candidates}")
        if self.gap < 1 or self.planning_horizon < 1 or self.optim_steps < 1:
            raise ValueError(f"planner gap, planning_horizon and optim_steps must be >= 1 (got {self.gap}, {self.planning_horizon}, {self.optim_steps})")

    @classmethod
    def from_config(cls, cfg: DictConfig | dict) -> PlannerConfig:
        """From a Hydra node, ignoring its non-field keys (e.g. the paper table ``paper``)."""
        values = OmegaConf.to_container(cfg, resolve=True) if isinstance(cfg, DictConfig) else dict(cfg)
        names = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in values.items() if k in names})


def make_latent_env(
    cfg: PlannerConfig, dynamics: CDiT, num_objects: int, contact_head=None, contact_input=None,
    raw_actions: ActionEncoder | None = None, object_tokens: bool = True,
) -> LatentEnv:
    """The latent env with the object-centric cost (contact term only when a head is given); with
    ``raw_actions`` (the action encoder) its actions are raw chunks of ``cfg.gap`` steps."""
    cost = ObjectCentricCost(contact_head, contact_input, cfg.lambda_plan)
    return LatentEnv(
        dynamics, num_objects, cost, history=cfg.history, gap=cfg.gap, latent_dim=dynamics.cfg.latent_dim,
        action_encoder=raw_actions, object_tokens=object_tokens, compile=cfg.compile, bf16=cfg.bf16,
    )


def make_planner(cfg: PlannerConfig, env: LatentEnv) -> SamplingPlanner:
    budget = dict(planning_horizon=cfg.planning_horizon, optim_steps=cfg.optim_steps, num_candidates=cfg.num_candidates, top_k=cfg.top_k)
    if cfg.name == "pf":
        return ParticleFilterPlanner(env, sigma=cfg.sigma, keep_means=cfg.keep_means, **budget)
    if cfg.name == "cem":
        return CEMPlanner(env, **budget)
    return MPPIPlanner(env, temperature=cfg.temperature, **budget)


def make_seeds(cfg: PlannerConfig, action_encoder: ActionEncoder) -> KeypointSeeds | None:
    """Keypoint seeds for the particle filter (None for CEM / MPPI or ``seeds=false``)."""
    if cfg.name != "pf" or not cfg.seeds:
        return None
    return KeypointSeeds(action_encoder, num_seeds=cfg.top_k, horizon=cfg.planning_horizon, gap=cfg.gap)
