"""``stage=dynamics`` and ``stage=contact``: train on the cached slots of a play dataset (OCE frozen)."""

from __future__ import annotations

import json
from pathlib import Path

import torch
import torch.nn as nn
import torch.nn.functional as F
from omegaconf import DictConfig, OmegaConf

from worlddp.data import keys as dk
from worlddp.data.dataset import PlayData
from worlddp.data.slots import SLOT_DIR, load_oce_run, open_slots, run_slot_card
from worlddp.envs import get_task, keys
from worlddp.modules.dynamics import (
    ActionEncoder,
    ActionEncoderConfig,
    CDiT,
    CDiTConfig,
    ContactHead,
    ContactHeadConfig,
    contact_loss,
)
from worlddp.modules.oce import SLOTS
from worlddp.train.trainer import TrainConfig, Trainer, make_logger, model_device

VAL_BATCHES = 4  # fixed validation windows / frames: VAL_BATCHES x batch_size


class WorldModel(nn.Module):
    """The action encoder and the CDiT, trained together on windows of cached slots."""

    def __init__(self, encoder: ActionEncoder, dynamics: CDiT):
        super().__init__()
        self.encoder, self.dynamics = encoder, dynamics

    def window_predictions(self, window) -> tuple[torch.Tensor, torch.Tensor]:
        """(predictions of frames 1..n-1 from the frames before, the frames 1..n-1) of a (B, n) window."""
        latents, gaps = window_moves(self, window)
        return self.dynamics(window[SLOTS][:, :-1], latents, gaps), window[SLOTS][:, 1:]


def window_moves(model: nn.Module, window) -> tuple[torch.Tensor, torch.Tensor]:
    """Latent actions (B, n-1, A) and time gaps (B, n-1) of the moves between a window's frames, from
    ``model.encoder`` (the action encoder of a ``WorldModel`` or a ``LeWorldModel``)."""
    chunks, lengths = window[dk.ACTION_CHUNK][:, :-1], window[dk.CHUNK_LEN][:, :-1]  # (B, K, L, 5), (B, K)
    b, k = lengths.shape
    latents = model.encoder(chunks.reshape(b * k, *chunks.shape[2:]), lengths.reshape(-1)).reshape(b, k, -1)
    steps = window[dk.STEP].squeeze(-1)
    return latents, (steps[:, 1:] - steps[:, :-1]).float()


def open_loop_errors(model: WorldModel, windows: list, horizons: tuple[int, ...] = (1, 3), slots: slice = slice(None),
                     context: int | None = None) -> dict:
    """Open-loop MSE of slots rolled out from each window's first frame, and its ratio to the error of
    copying that frame (``error_ratio_h`` < 1: better than standing still), summed over ``windows``;
    ``slots`` selects the slots scored (default: all), ``context`` the frames each prediction sees."""
    model_err, copy_err = dict.fromkeys(horizons, 0.0), dict.fromkeys(horizons, 0.0)
    for window in windows:
        window = window.to(model_device(model))
        frames = window[SLOTS]
        latents, gaps = window_moves(model, window)
        rolled = model.dynamics.rollout(frames[:, :1], latents[:, : max(horizons)], gaps[:, : max(horizons)], context)[:, :, slots]
        truth = frames[:, :, slots]
        for h in horizons:
            model_err[h] += F.mse_loss(rolled[:, h - 1], truth[:, h]).item()
            copy_err[h] += F.mse_loss(truth[:, 0], truth[:, h]).item()
    return {f"error_ratio_{h}": model_err[h] / copy_err[h] for h in horizons} | {
        f"mse_{h}": model_err[h] / len(windows) for h in horizons
    }


def open_slot_data(cfg: DictConfig) -> tuple[PlayData, dict]:
    data = PlayData(cfg.data)
    if not cfg.slots:
        caches = sorted(p.name for p in (Path(cfg.data) / SLOT_DIR).glob("*")) if (Path(cfg.data) / SLOT_DIR).exists() else []
        raise ValueError(f"stage={cfg.stage} needs slots=NAME, a slot cache of {cfg.data} (there: {caches or 'none'}; make one with recipes/encode.py)")
    data.join(open_slots(cfg.data, cfg.slots))
    return data, run_slot_card(cfg)


def fixed_batches(buffer, seed: int) -> list:
    """``VAL_BATCHES`` samples of ``buffer`` drawn with their own seeded generator (the same every call)."""
    buffer.set_rng(torch.Generator().manual_seed(seed))
    return [buffer.sample() for _ in range(VAL_BATCHES)]


def finish_run(trainer: Trainer, cfg: DictConfig, out_dir: Path, stage: str, extra: dict) -> dict:
    metrics = trainer.fit(resume=cfg.resume, run_config=cfg)
    result = {"stage": stage, "steps": trainer.step, **extra, **metrics}
    if trainer.dist.is_main:
        (out_dir / "metrics.json").write_text(json.dumps(result, indent=1))
    return result


def build_world_model(cfg: DictConfig, slot_card: dict) -> WorldModel:
    """The action encoder and CDiT of a run's config, sized by the slot cache it trains on."""
    dyn = cfg.dynamics
    return WorldModel(
        ActionEncoder(ActionEncoderConfig(**OmegaConf.to_container(cfg.action_encoder))),
        CDiT(CDiTConfig(num_slots=slot_card["num_slots"], slot_dim=slot_card["slot_dim"], latent_dim=cfg.action_encoder.latent_dim,
                        depth=dyn.depth, heads=dyn.heads, mlp_ratio=dyn.mlp_ratio, max_context=dyn.n_frames - 1,
                        hidden=dyn.get("hidden"))),
    )


def flatten_slots(slots: torch.Tensor) -> torch.Tensor:
    """(B, N, d) -> (B, N d): the contact head's ``slots`` input."""
    return slots.flatten(-2)


class ReconstructionMean(nn.Module):
    """(B, N, d) slots -> (B, D): the mean over patches of the frozen OCE decoder's reconstruction."""

    def __init__(self, decoder: nn.Module):
        super().__init__()
        self.decoder = decoder.requires_grad_(False)

    def forward(self, slots: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            return self.decoder(slots)[1].mean(1)  # (B, P, D) -> (B, D)


def contact_inputs(cfg: DictConfig, slot_card: dict):
    """(slots (B, N, d) -> contact-head input, its size) for ``contact.input``: flattened slots, or the
    mean over patches of the frozen OCE decoder's reconstruction from the slots (the paper's "mean of
    patch features", computable from predicted slots at planning time). Both are picklable, so policies
    that hold them can go to collector workers."""
    if cfg.contact.input == "slots":
        return flatten_slots, slot_card["num_slots"] * slot_card["slot_dim"]
    if cfg.contact.input != "reconstruction":
        raise ValueError(f"contact.input={cfg.contact.input!r} is not one of slots, reconstruction")
    _, oce, backbone, _ = load_oce_run(slot_card["source"]["run"])
    return ReconstructionMean(oce.decoder), backbone.feature_dim


def build_contact_head(cfg: DictConfig, in_dim: int, num_objects: int) -> ContactHead:
    head_cfg = ContactHeadConfig(input=cfg.contact.input, hidden=cfg.contact.hidden, num_objects=num_objects)
    return ContactHead(head_cfg, in_dim=in_dim)


def train_dynamics(cfg: DictConfig, out_dir: Path) -> dict:
    data, slot_card = open_slot_data(cfg)
    dyn = cfg.dynamics
    model = build_world_model(cfg, slot_card)
    train_cfg = TrainConfig(**OmegaConf.to_container(cfg.train))
    generator = torch.Generator().manual_seed(train_cfg.seed)
    windows = dict(n_frames=dyn.n_frames, window=dyn.window, stride=dyn.get("stride"))
    buffer = data.dynamics_windows(cfg.batch_size, split="train", **windows)
    buffer.set_rng(generator)
    split = "val" if len(data.slots("val")) else "train"
    val = fixed_batches(data.dynamics_windows(cfg.batch_size, split=split, **windows), seed=1)

    def loss_fn(model, window):
        predicted, target = model.window_predictions(window)
        return {"loss": F.mse_loss(predicted, target)}

    def evaluate(step: int) -> dict:
        return open_loop_errors(model, val)

    logger = make_logger(cfg.logger.backend, out_dir, "dynamics", cfg.logger.mode)
    trainer = Trainer(model, loss_fn, buffer.sample, generator, train_cfg, out_dir, logger, evaluate)
    return finish_run(trainer, cfg, out_dir, "dynamics", {"task": data.task, "slots": cfg.slots, "val_windows": VAL_BATCHES * cfg.batch_size})


def auroc(scores: torch.Tensor, labels: torch.Tensor) -> float:
    """Area under the ROC curve (probability that a positive outranks a negative); nan without both."""
    labels = labels.bool()
    pos, neg = scores[labels], scores[~labels]
    if len(pos) == 0 or len(neg) == 0:
        return float("nan")
    ranks = torch.cat([pos, neg]).argsort().argsort().float() + 1  # ties are rare for float logits
    return float((ranks[: len(pos)].sum() - len(pos) * (len(pos) + 1) / 2) / (len(pos) * len(neg)))


def contact_aurocs(head: ContactHead, inputs, frames: list, objects: tuple[str, ...]) -> dict:
    device = model_device(head)
    logits = torch.cat([head(inputs(f[SLOTS].to(device))).cpu() for f in frames])
    labels = torch.cat([f[keys.CONTACT] for f in frames])
    return {f"auroc_{name}": auroc(logits[:, i], labels[:, i]) for i, name in enumerate(objects)}


def train_contact(cfg: DictConfig, out_dir: Path) -> dict:
    data, slot_card = open_slot_data(cfg)
    objects = get_task(data.task).objects
    inputs, in_dim = contact_inputs(cfg, slot_card)
    model = build_contact_head(cfg, in_dim, len(objects))
    train_cfg = TrainConfig(**OmegaConf.to_container(cfg.train))
    generator = torch.Generator().manual_seed(train_cfg.seed)
    buffer = data.frames(cfg.batch_size, split="train")
    buffer.set_rng(generator)
    split = "val" if len(data.slots("val")) else "train"
    val = fixed_batches(data.frames(cfg.batch_size, split=split), seed=1)

    def loss_fn(model, frames):
        return {"loss": contact_loss(model(inputs(frames[SLOTS])), frames[keys.CONTACT])}

    def evaluate(step: int) -> dict:
        return contact_aurocs(model, inputs, val, objects)

    logger = make_logger(cfg.logger.backend, out_dir, "contact", cfg.logger.mode)
    trainer = Trainer(model, loss_fn, buffer.sample, generator, train_cfg, out_dir, logger, evaluate)
    if isinstance(inputs, nn.Module):  # the frozen OCE decoder: beside the head
        inputs.to(trainer.device)
    return finish_run(trainer, cfg, out_dir, "contact", {"task": data.task, "slots": cfg.slots, "val_frames": VAL_BATCHES * cfg.batch_size})
