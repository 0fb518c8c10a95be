"""``stage=policy``: train the goal-conditioned diffusion policy on (current, goal) pairs of cached slots.

Goals are drawn uniformly 1..H steps after the current frame inside its episode, and the H-step action
chunk is zero after the goal (the paper's randomised goal sampling). The normaliser is fitted on
training pairs before the first step. Validation: the MSE of DDIM-sampled chunks (EMA weights) to the
ground-truth chunks of held-out pairs, and its ratio to the zero chunk's and the training-mean chunk's.
"""

from __future__ import annotations

from pathlib import Path

import torch
import torch.nn.functional as F
from omegaconf import DictConfig, OmegaConf

from worlddp.data import keys as dk
from worlddp.envs import keys
from worlddp.modules.diffusion import (
    DiffusionPolicy,
    DiffusionPolicyConfig,
    policy_context,
)
from worlddp.modules.oce import SLOTS
from worlddp.train.trainer import TrainConfig, Trainer, make_logger, model_device
from worlddp.train.world_model_stage import (
    VAL_BATCHES,
    finish_run,
    fixed_batches,
    open_slot_data,
)

NORMALIZER_BATCHES = 32  # training batches the normaliser statistics come from


def build_policy(cfg: DictConfig, slot_card: dict) -> DiffusionPolicy:
    """The diffusion policy of ``cfg.policy``, sized by the slot cache it trains on."""
    p = cfg.policy
    return DiffusionPolicy(
        DiffusionPolicyConfig(
            num_slots=slot_card["num_slots"], slot_dim=slot_card["slot_dim"], horizon=p.horizon, hidden=p.hidden, depth=p.depth,
            heads=p.heads, dropout=p.dropout, train_steps=p.train_steps, inference_steps=p.inference_steps,
        ),
        ema_decay=p.ema_decay,
    )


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
    return {"chunk_mse": sampled / n, "zero_mse": zero / n, "mean_mse": mean / n, "ratio_to_zero": sampled / zero, "ratio_to_mean": sampled / mean}


def train_policy(cfg: DictConfig, out_dir: Path) -> dict:
    data, slot_card = open_slot_data(cfg)
    policy = build_policy(cfg, slot_card)
    horizon = policy.cfg.horizon
    train_cfg = TrainConfig(**OmegaConf.to_container(cfg.train))
    generator = torch.Generator().manual_seed(train_cfg.seed)
    buffer = data.policy_pairs(cfg.batch_size, split="train", horizon=horizon)
    fitting = fixed_batches(buffer, seed=train_cfg.seed + 1000) + [buffer.sample() for _ in range(NORMALIZER_BATCHES - VAL_BATCHES)]
    chunks = torch.cat([b[dk.ACTION_CHUNK] for b in fitting])
    real = ~torch.cat([b[dk.ACTION_IS_PAD] for b in fitting])
    policy.normalizer.fit(chunks[real], torch.cat([pair_context(b) for b in fitting]))
    mean_chunk = chunks.mean(0)  # (H, 5), padding included: the best constant chunk
    buffer.set_rng(generator)
    split = "val" if len(data.slots("val")) else "train"
    val = fixed_batches(data.policy_pairs(cfg.batch_size, split=split, horizon=horizon), seed=1)

    def loss_fn(model, pairs):
        return {"loss": model.loss(pair_context(pairs), pairs[dk.ACTION_CHUNK])}

    def evaluate(step: int) -> dict:
        return chunk_errors(policy, val, mean_chunk)

    logger = make_logger(cfg.logger.backend, out_dir, "policy", cfg.logger.mode)
    trainer = Trainer(policy, loss_fn, buffer.sample, generator, train_cfg, out_dir, logger, evaluate, after_step=DiffusionPolicy.update_ema)
    extra = {"task": data.task, "slots": cfg.slots, "horizon": horizon, "val_pairs": VAL_BATCHES * cfg.batch_size}
    return finish_run(trainer, cfg, out_dir, "policy", extra)
