"""Planner configuration (the ``conf/planner/*.yaml`` groups) and the factories that build the latent
env, the planner and its seeds from it."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields

import torch.nn as nn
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
from worlddp.planning.prior import LatentPrior
from worlddp.planning.seeds import KeypointSeeds, PlaySeeds

PLAY_SEQUENCES = 4096  # real play sequences in the library of play seeds

PLANNERS = ("pf", "cem", "mppi")
SEEDS = ("play", "nearby", "keypoints", "none")


@dataclass(frozen=True)
class PlannerConfig:
    """One planner's settings. Defaults: the paper's particle filter for Cube-Single (T=3, Q=600,
    sigma=1.0, M=10, L=20, lambda_plan=0.1). ``gap`` (env steps per latent action) is ours: the paper
    does not state it. CEM and MPPI read the same budget (T, Q, top-k = M, L) and ignore ``sigma``."""

    name: str = "pf"
    planning_horizon: int = 3  # T
    num_candidates: int = 600  # Q
    sigma: float = 1.0  # PF sampling std around each particle
    anneal: float = 0.1  # PF: the last iteration's sigma / the first's, geometric (1: the paper's constant sigma)
    top_k: int = 10  # M
    optim_steps: int = 20  # L
    lambda_plan: float = 0.1  # weight of the contact cross-entropy
    lambda_motion: float = 0.0  # weight of the per-move unexplained-motion penalty (0: off, the paper's cost)
    running_cost: bool = False  # rank plans by the cost summed over all imagined frames (False: the last, the paper)
    gap: int = 30
    history: int = 1  # frames of slot history in the latent state
    keep_means: bool = True  # PF: the particles are candidates of the next step too
    seeds: str = "play"  # PF: play (real play sequences) | nearby (those that started nearest the current state) |
    #                      keypoints (the paper's) | none (the prior's mean)
    prior: bool = True  # search where the latents of real play chunks live (worlddp.planning.prior)
    real_latents: bool = False  # replace each candidate latent by the nearest real play chunk's (needs prior)
    temperature: float = 0.5  # MPPI, on the standardised elite returns
    compile: bool = False  # torch.compile the CDiT step of the latent env
    bf16: bool = False  # bfloat16 autocast of the CDiT step

    def __post_init__(self):
        if self.name not in PLANNERS:
            raise ValueError(f"planner name={self.name!r} is not one of {PLANNERS}")
        if not 1 <= self.top_k <= self.num_candidates:
            raise ValueError(f"planner top_k={self.top_k} must be in 1..num_candidates={self.num_candidates}")
        if self.gap < 1 or self.planning_horizon < 1 or self.optim_steps < 1:
            raise ValueError(
                f"planner gap, planning_horizon and optim_steps must be >= 1 (got {self.gap}, "
                f"{self.planning_horizon}, {self.optim_steps})"
            )
        if not (math.isfinite(self.sigma) and self.sigma > 0):
            raise ValueError(f"planner.sigma={self.sigma} must be a positive finite number")
        if not 0 < self.anneal <= 1:
            raise ValueError(f"planner.anneal={self.anneal} must be in (0, 1] (1: a constant sigma)")
        if self.seeds not in SEEDS:
            raise ValueError(f"planner.seeds={self.seeds!r} is not one of {SEEDS}")
        if self.name in ("cem", "mppi") and self.top_k < 2:
            raise ValueError(f"planner top_k={self.top_k}: {self.name} refits a std to its elites and needs top_k >= 2")

    @classmethod
    def from_config(cls, cfg: DictConfig | dict) -> PlannerConfig:
        """From a Hydra node, ignoring its non-field keys (e.g. the paper table ``paper``)."""
        values = OmegaConf.to_container(cfg, resolve=True) if isinstance(cfg, DictConfig) else dict(cfg)
        names = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in values.items() if k in names})


def trained_moves(window: int, n_frames: int, stride: int | None = None) -> tuple[int, int]:
    """(the longest single move, the longest span) in env steps of a world model trained on ``n_frames``
    frames at random increasing steps inside ``window`` steps (or every ``stride`` steps)."""
    if stride is not None:
        return stride, stride * (n_frames - 1)
    return window - (n_frames - 1), window - 1


def check_time_scale(
    cfg: PlannerConfig, window: int, n_frames: int, stride: int | None = None, where: str = "the world model"
) -> None:
    """Refuse a planner whose moves (``gap``) or imagined span (T x ``gap``) the world model never saw in
    training: a latent action stands for ``gap`` env steps everywhere."""
    longest_move, longest_span = trained_moves(window, n_frames, stride)
    span = cfg.planning_horizon * cfg.gap
    trained = f"dynamics.window={window}, n_frames={n_frames}" + (f", stride={stride}" if stride else "")
    if cfg.gap > longest_move:
        raise ValueError(
            f"planner gap={cfg.gap} env steps per latent action, but {where} ({trained}) was trained on moves of at "
            "most "
            f"{longest_move} steps: lower planner.gap or train on a longer dynamics.window"
        )
    if span > longest_span:
        raise ValueError(
            f"planner T x gap = {cfg.planning_horizon} x {cfg.gap} = {span} env steps, but {where} ({trained}) was "
            "trained on "
            f"windows spanning at most {longest_span} steps: lower planner.gap or planner.planning_horizon, or train "
            "on a "
            f"dynamics.window of at least {span + 1}"
        )
    if stride is not None and cfg.gap != stride:
        raise ValueError(
            f"planner gap={cfg.gap}, but {where} was trained on fixed moves of stride={stride} steps: use "
            f"planner.gap={stride}"
        )


def make_latent_env(
    cfg: PlannerConfig,
    dynamics: CDiT,
    num_objects: int,
    contact_head=None,
    contact_input=None,
    raw_actions: ActionEncoder | None = None,
    object_tokens: bool = True,
    prior: LatentPrior | None = None,
    members: Sequence[CDiT] = (),
    move_penalty: nn.Module | None = None,
) -> LatentEnv:
    """The latent env with the object-centric cost (contact term only when a head is given); with
    ``raw_actions`` (the action encoder) its actions are raw chunks of ``cfg.gap`` steps; with ``prior`` its
    latent actions live in the prior's box (``TrainedWorldModel.latent_env`` passes one when ``cfg.prior``);
    with ensemble ``members`` each imagined frame costs what the least favourable CDiT predicts; each move
    also pays ``move_penalty`` (before, after) when given."""
    cost = ObjectCentricCost(contact_head, contact_input, cfg.lambda_plan, cfg.lambda_motion, move_penalty)
    return LatentEnv(
        dynamics,
        num_objects,
        cost,
        history=cfg.history,
        gap=cfg.gap,
        latent_dim=dynamics.cfg.latent_dim,
        action_encoder=raw_actions,
        object_tokens=object_tokens,
        compile=cfg.compile,
        bf16=cfg.bf16,
        action_prior=prior,
        running_cost=cfg.running_cost,
        members=members,
    )


def make_planner(cfg: PlannerConfig, env: LatentEnv) -> SamplingPlanner:
    budget = dict(
        planning_horizon=cfg.planning_horizon,
        optim_steps=cfg.optim_steps,
        num_candidates=cfg.num_candidates,
        top_k=cfg.top_k,
        real_latents=cfg.real_latents,
    )
    if cfg.name == "pf":
        return ParticleFilterPlanner(env, sigma=cfg.sigma, keep_means=cfg.keep_means, anneal=cfg.anneal, **budget)
    if cfg.name == "cem":
        return CEMPlanner(env, **budget)
    return MPPIPlanner(env, temperature=cfg.temperature, **budget)


def make_seeds(cfg: PlannerConfig, action_encoder: ActionEncoder, play_chunks=None) -> KeypointSeeds | PlaySeeds | None:
    """The particle filter's seeds (None for CEM / MPPI or ``seeds=none``). ``play_chunks(length, count,
    starts=False)`` gives real play chunks (count, length, 5), and with ``starts`` the states (count, N, d)
    they start from too: T consecutive chunks of ``gap`` steps for ``play`` and ``nearby`` seeds (one per
    candidate, so the first iteration ranks real sequences), the yaw and gripper columns of ``keypoints``
    seeds."""
    if cfg.name != "pf" or cfg.seeds == "none":
        return None
    if cfg.seeds in ("play", "nearby"):
        if play_chunks is None:
            raise ValueError(
                f"planner.seeds={cfg.seeds} needs the play data's chunks: use seeds=keypoints or none without them"
            )
        length, starts = cfg.planning_horizon * cfg.gap, None
        if cfg.seeds == "nearby":
            sequences, starts = play_chunks(length, PLAY_SEQUENCES, starts=True)
        else:
            sequences = play_chunks(length, PLAY_SEQUENCES)
        sequences = sequences.reshape(
            len(sequences), cfg.planning_horizon, cfg.gap, sequences.shape[-1]
        )  # (K, T, gap, 5)
        return PlaySeeds(action_encoder, sequences, num_seeds=cfg.num_candidates, starts=starts)
    reference = None if play_chunks is None else play_chunks(cfg.gap, PLAY_SEQUENCES)
    return KeypointSeeds(
        action_encoder, num_seeds=cfg.top_k, horizon=cfg.planning_horizon, gap=cfg.gap, reference=reference
    )
