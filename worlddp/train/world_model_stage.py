"""``stage=dynamics`` and ``stage=contact``: train on the cached slots of a play dataset (OCE frozen)."""

from __future__ import annotations

import json
from pathlib import Path

import torch
import torch.nn as nn
import torch.nn.functional as F
from omegaconf import DictConfig, OmegaConf

from worlddp.data.dataset import PlayData
from worlddp.data.entity_states import open_tokens_like
from worlddp.data.slots import SLOT_DIR, open_slots, run_slot_card
from worlddp.data.windows import VAL_BATCHES, fixed_batches, window_predictions
from worlddp.envs import get_task, keys
from worlddp.eval.world_model import contact_aurocs, open_loop_errors
from worlddp.modules.dynamics import contact_loss
from worlddp.modules.oce import SLOTS
from worlddp.runs.builders import build_contact_head, build_world_model
from worlddp.runs.loaders import contact_inputs, shared_action_encoder
from worlddp.train.trainer import TrainConfig, Trainer, make_logger


def open_slot_data(cfg: DictConfig) -> tuple[PlayData, dict]:
    data = PlayData(cfg.data)
    if not cfg.slots:
        caches = (
            sorted(p.name for p in (Path(cfg.data) / SLOT_DIR).glob("*"))
            if (Path(cfg.data) / SLOT_DIR).exists()
            else []
        )
        raise ValueError(
            f"stage={cfg.stage} needs slots=NAME, a slot cache of {cfg.data} (there: {caches or 'none'}; make one "
            "with recipes/encode.py)"
        )
    data.join(open_slots(cfg.data, cfg.slots))
    return data, run_slot_card(cfg)


def finish_run(trainer: Trainer, cfg: DictConfig, out_dir: Path, stage: str, extra: dict) -> dict:
    metrics = trainer.fit(resume=cfg.resume, run_config=cfg)
    result = {"stage": stage, "steps": trainer.step, **extra, **metrics}
    if trainer.dist.is_main:
        (out_dir / "metrics.json").write_text(json.dumps(result, indent=1))
    return result


def train_dynamics(cfg: DictConfig, out_dir: Path) -> dict:
    data, slot_card = open_slot_data(cfg)
    dyn = cfg.dynamics
    replay = None
    if dyn.get("action_replay") is not None:
        if not 0 < dyn.action_replay_fraction < 1:
            raise ValueError(
                f"dynamics.action_replay needs a share of each batch in (0, 1) "
                f"(dynamics.action_replay_fraction={dyn.action_replay_fraction})"
            )
        replay = open_tokens_like(dyn.action_replay, cfg.data, cfg.slots, slot_card, "dynamics.action_replay")
    model = build_world_model(cfg, slot_card)
    if dyn.get("action_encoder_from") is not None:  # an ensemble member: another run's latent actions, frozen
        model.encoder.load_state_dict(shared_action_encoder(cfg, dyn.action_encoder_from).state_dict())
        model.encoder.requires_grad_(False)
    train_cfg = TrainConfig(**OmegaConf.to_container(cfg.train))
    generator = torch.Generator().manual_seed(train_cfg.seed)
    windows = dict(n_frames=dyn.n_frames, window=dyn.window, stride=dyn.get("stride"))
    replay_batch = 0 if replay is None else round(cfg.batch_size * dyn.action_replay_fraction)
    buffer = data.dynamics_windows(cfg.batch_size - replay_batch, split="train", **windows)
    buffer.set_rng(generator)
    split = data.held_out_split
    val = fixed_batches(data.dynamics_windows(cfg.batch_size, split=split, **windows), seed=1)
    sample = buffer.sample
    if replay is not None:
        replay_buffer = replay.dynamics_windows(replay_batch, split="train", **windows)
        replay_buffer.set_rng(generator)
        replay_val = fixed_batches(replay.dynamics_windows(cfg.batch_size, split=replay.held_out_split, **windows), 1)

        def sample():  # (B, n): play windows, then action-replay windows
            return torch.cat([buffer.sample(), replay_buffer.sample()])

    def loss_fn(model, window):
        predicted, target = window_predictions(model, window)
        return {"loss": F.mse_loss(predicted, target)}

    def evaluate(step: int) -> dict:
        errors = open_loop_errors(model, val)
        if replay is not None:
            errors |= {f"replay_{k}": v for k, v in open_loop_errors(model, replay_val).items()}
        return errors

    logger = make_logger(cfg.logger.backend, out_dir, "dynamics", cfg.logger.mode)
    trainer = Trainer(model, loss_fn, sample, generator, train_cfg, out_dir, logger, evaluate)
    return finish_run(
        trainer,
        cfg,
        out_dir,
        "dynamics",
        {"task": data.task, "slots": cfg.slots, "val_windows": VAL_BATCHES * cfg.batch_size},
    )


def train_contact(cfg: DictConfig, out_dir: Path) -> dict:
    data, slot_card = open_slot_data(cfg)
    objects = get_task(data.task).objects
    inputs, in_dim = contact_inputs(cfg, slot_card)
    model = build_contact_head(cfg, in_dim, len(objects))
    train_cfg = TrainConfig(**OmegaConf.to_container(cfg.train))
    generator = torch.Generator().manual_seed(train_cfg.seed)
    buffer = data.frames(cfg.batch_size, split="train")
    buffer.set_rng(generator)
    split = data.held_out_split
    val = fixed_batches(data.frames(cfg.batch_size, split=split), seed=1)

    def loss_fn(model, frames):
        return {"loss": contact_loss(model(inputs(frames[SLOTS])), frames[keys.CONTACT])}

    def evaluate(step: int) -> dict:
        return contact_aurocs(model, inputs, val, objects)

    logger = make_logger(cfg.logger.backend, out_dir, "contact", cfg.logger.mode)
    trainer = Trainer(model, loss_fn, buffer.sample, generator, train_cfg, out_dir, logger, evaluate)
    if isinstance(inputs, nn.Module):  # the frozen OCE decoder: beside the head
        inputs.to(trainer.device)
    return finish_run(
        trainer,
        cfg,
        out_dir,
        "contact",
        {"task": data.task, "slots": cfg.slots, "val_frames": VAL_BATCHES * cfg.batch_size},
    )
