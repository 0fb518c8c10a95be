"""``stage=policy``: train the goal-conditioned diffusion policy on (current, goal) pairs of cached slots.

Goals are drawn uniformly 1..H steps after the current frame inside its episode, and the H-step action
chunk is zero after the goal (the paper's randomised goal sampling). The normaliser is fitted on
training pairs before the first step. Validation: the MSE of DDIM-sampled chunks (EMA weights) to the
ground-truth chunks of held-out pairs, and its ratio to the zero chunk's and the training-mean chunk's.

With ``policy.imagined_goals=RUN`` (a ``stage=dynamics`` run on the same slot cache; not in the paper),
the goal slots of a fraction ``policy.imagined_fraction`` of each training batch are the world model's
prediction of the goal frame from the current slots and the real actions in between: the subgoals the
hierarchy hands the policy are such predictions, blurrier than real frames, and a policy trained on
real frames alone does not reach them (README, "WorldDP").

With ``policy.contact_focus=[OBJECT, ...]`` (names of the task's objects; not in the paper) a fraction
``policy.contact_focus_fraction`` of each batch's pairs straddle a frame in which the gripper touches one of
them (``PolicyPairSampler``): a button press or a handle pull is 1-3 % of the scene's play frames, and
uniform pairs rarely ask the policy for one. Validation then also reports the chunk errors on held-out
pairs drawn that way (``focus_*``).

With ``policy.init_from=RUN`` (a ``stage=policy`` run on the same cache and of the same shape) training
starts from that run's weights under this run's own schedule: more steps without paying for the first ones.
"""

from __future__ import annotations

from pathlib import Path

import torch
import torch.nn.functional as F
from omegaconf import DictConfig, OmegaConf

from worlddp.data import keys as dk
from worlddp.data.windows import VAL_BATCHES, fixed_batches
from worlddp.envs import get_task, keys
from worlddp.modules.diffusion import (
    DiffusionPolicy,
    policy_context,
)
from worlddp.modules.oce import SLOTS
from worlddp.modules.world_model import WorldModel
from worlddp.runs.builders import build_policy, build_world_model
from worlddp.runs.reading import load_run, run_config, same_path
from worlddp.train.trainer import TrainConfig, Trainer, make_logger, model_device
from worlddp.train.world_model_stage import finish_run, open_slot_data

NORMALIZER_BATCHES = 32  # training batches the normaliser statistics come from


def pair_context(pairs) -> torch.Tensor:
    """The raw conditioning vectors (B, C) of sampled (current, goal) pairs."""
    return policy_context(pairs[SLOTS], pairs["goal"][SLOTS], pairs[keys.EE_POS], pairs[keys.EE_VEL])


def chunk_errors(policy: DiffusionPolicy, pairs: list, mean_chunk: torch.Tensor, seed: int = 0) -> dict:
    """MSE of sampled chunks to the true ones, beside the zero chunk's and the mean chunk's, and ratios."""
    generator = torch.Generator().manual_seed(seed)
    sampled = zero = mean = 0.0
    for batch in pairs:
        batch = batch.to(model_device(policy))
        truth = batch[dk.ACTION_CHUNK]
        sampled += F.mse_loss(policy.sample(pair_context(batch), generator=generator), truth).item()
        zero += truth.pow(2).mean().item()
        mean += F.mse_loss(mean_chunk.to(truth.device).expand_as(truth), truth).item()
    n = len(pairs)
    return {
        "chunk_mse": sampled / n,
        "zero_mse": zero / n,
        "mean_mse": mean / n,
        "ratio_to_zero": sampled / zero,
        "ratio_to_mean": sampled / mean,
    }


class ImaginedGoals:
    """Replaces the goal slots of a random ``fraction`` of a batch of pairs by the world model's one-move
    prediction of them from the current slots, over the real chunk between them (``goal_offset`` steps)."""

    def __init__(self, model: WorldModel, fraction: float):
        if not 0 < fraction <= 1:
            raise ValueError(f"policy.imagined_fraction={fraction} must be in (0, 1]")
        self.model, self.fraction = model.requires_grad_(False).eval(), float(fraction)

    @torch.no_grad()
    def __call__(self, pairs):
        slots, goal, k = pairs[SLOTS], pairs["goal"][SLOTS], pairs[dk.GOAL_OFFSET]  # (B, N, d), (B, N, d), (B,)
        self.model.to(slots.device)
        latents = self.model.encoder(pairs[dk.ACTION_CHUNK], k)  # (B, A): the padding after the goal is masked
        imagined = self.model.dynamics.rollout(slots[:, None], latents[:, None], k[:, None].float())[:, 0]
        chosen = torch.rand(len(k), device=slots.device) < self.fraction
        pairs.set(("goal", SLOTS), torch.where(chosen[:, None, None], imagined, goal))
        return pairs


def run_on_this_cache(cfg: DictConfig, option: str, stage: str) -> str | None:
    """The run ``policy.<option>`` names (None if none), refused unless it is a ``stage`` run trained on
    this run's slot cache."""
    run = cfg.policy.get(option)
    if run is None:
        return None
    other = run_config(run, stage)
    if not same_path(other.data, cfg.data) or other.slots != cfg.slots:
        raise ValueError(
            f"policy.{option}={run} was trained on {other.data} slots {other.slots}, this policy on "
            f"{cfg.data} slots {cfg.slots}: give a stage={stage} run of the same slot cache"
        )
    return run


def imagined_goals(cfg: DictConfig, slot_card: dict) -> ImaginedGoals | None:
    """``policy.imagined_goals``: the world model of that dynamics run on the same slot cache."""
    run = run_on_this_cache(cfg, "imagined_goals", "dynamics")
    if run is None:
        return None
    _, model = load_run(run, lambda c: build_world_model(c, slot_card), "dynamics")
    return ImaginedGoals(model, cfg.policy.imagined_fraction)


def start_from(cfg: DictConfig, slot_card: dict, policy: DiffusionPolicy) -> bool:
    """``policy.init_from``: fill ``policy`` with the weights (EMA and normaliser too) of that stage=policy
    run, checked to share the slot cache and the policy's shape. Whether it did."""
    run = run_on_this_cache(cfg, "init_from", "policy")
    if run is None:
        return False
    _, trained = load_run(run, lambda c: build_policy(c, slot_card), "policy")
    if trained.cfg != policy.cfg:
        raise ValueError(
            f"policy.init_from={run} is a {trained.cfg}, this run builds a {policy.cfg}: "
            "give the same policy.* settings"
        )
    policy.load_state_dict(trained.state_dict())
    return True


def contact_focus(cfg: DictConfig, data) -> torch.Tensor | None:
    """``policy.contact_focus``: the play rows in which the gripper touches one of the named objects."""
    names = cfg.policy.get("contact_focus")
    if not names:
        return None
    rows = data.contact_rows(get_task(data.task).object_indices(names, "policy.contact_focus"))
    if not len(rows):
        raise ValueError(f"policy.contact_focus={list(names)}: the play of {data.root} never touches them")
    return rows


def focus_batches(data, rows: torch.Tensor | None, batch_size: int, horizon: int, count: int = VAL_BATCHES) -> list:
    """``count`` fixed held-out batches whose pairs all straddle a focus row; none without focus rows in that
    split."""
    split = data.held_out_split
    if rows is None or not torch.isin(rows // data.episode_len, data.slots(split)).any():
        return []
    pairs = data.policy_pairs(batch_size, split, horizon, rows, focus_fraction=1.0)
    return fixed_batches(pairs, seed=2, count=count)


def train_policy(cfg: DictConfig, out_dir: Path) -> dict:
    data, slot_card = open_slot_data(cfg)
    policy = build_policy(cfg, slot_card)
    initialised = not cfg.resume and start_from(cfg, slot_card, policy)
    imagine = imagined_goals(cfg, slot_card)
    horizon = policy.cfg.horizon
    train_cfg = TrainConfig(**OmegaConf.to_container(cfg.train))
    generator = torch.Generator().manual_seed(train_cfg.seed)
    focus = contact_focus(cfg, data)
    fraction = cfg.policy.contact_focus_fraction if focus is not None else 0.0
    buffer = data.policy_pairs(cfg.batch_size, "train", horizon, focus_rows=focus, focus_fraction=fraction)
    fitting = fixed_batches(buffer, seed=train_cfg.seed + 1000) + [
        buffer.sample() for _ in range(NORMALIZER_BATCHES - VAL_BATCHES)
    ]
    chunks = torch.cat([b[dk.ACTION_CHUNK] for b in fitting])
    real = ~torch.cat([b[dk.ACTION_IS_PAD] for b in fitting])
    if not initialised:  # a started policy keeps the normaliser it was trained with
        policy.normalizer.fit(chunks[real], torch.cat([pair_context(b) for b in fitting]))
    mean_chunk = chunks.mean(0)  # (H, 5), padding included: the best constant chunk
    buffer.set_rng(generator)
    split = data.held_out_split
    val = fixed_batches(data.policy_pairs(cfg.batch_size, split=split, horizon=horizon), seed=1)
    focus_val = focus_batches(data, focus, cfg.batch_size, horizon)

    def loss_fn(model, pairs):
        if imagine is not None:
            pairs = imagine(pairs)
        return {"loss": model.loss(pair_context(pairs), pairs[dk.ACTION_CHUNK])}

    def evaluate(step: int) -> dict:
        errors = chunk_errors(policy, val, mean_chunk)
        if focus_val:
            errors |= {f"focus_{name}": value for name, value in chunk_errors(policy, focus_val, mean_chunk).items()}
        return errors

    logger = make_logger(cfg.logger.backend, out_dir, "policy", cfg.logger.mode)
    trainer = Trainer(
        policy,
        loss_fn,
        buffer.sample,
        generator,
        train_cfg,
        out_dir,
        logger,
        evaluate,
        after_step=DiffusionPolicy.update_ema,
    )
    extra = {
        "task": data.task,
        "slots": cfg.slots,
        "horizon": horizon,
        "val_pairs": VAL_BATCHES * cfg.batch_size,
        "imagined_goals": cfg.policy.get("imagined_goals"),
        "init_from": cfg.policy.get("init_from"),
        "contact_focus": None if focus is None else list(cfg.policy.contact_focus),
        "contact_focus_fraction": fraction,
    }
    return finish_run(trainer, cfg, out_dir, "policy", extra)
