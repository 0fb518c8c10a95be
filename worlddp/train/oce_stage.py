"""``stage=oce``: train the Object-Centric Encoder on cached backbone features of a play dataset."""

from __future__ import annotations

import json
from pathlib import Path

import torch
from omegaconf import DictConfig, OmegaConf

from worlddp.data import keys as dk
from worlddp.data.dataset import PlayData
from worlddp.data.features import open_features
from worlddp.envs import get_task, keys
from worlddp.figures import mask_comparison
from worlddp.modules.backbones import FEATURES, make_backbone
from worlddp.modules.oce import (
    OCELossConfig,
    entity_ids,
    mask_iou,
    oce_loss,
    patch_targets,
)
from worlddp.runs.builders import build_oce
from worlddp.train.trainer import TrainConfig, Trainer, make_logger, model_device

VAL_FRAMES = 512  # fixed validation frames: evenly spaced over the validation episodes


def train_oce(cfg: DictConfig, out_dir: Path) -> dict:
    data = PlayData(cfg.data, rendition=cfg.rendition)
    spec = get_task(data.task)
    backbone = make_backbone(cfg.backbone.name, cfg.backbone.patch_size, cfg.backbone.weights)
    data.join(open_features(cfg.data, data.rendition_name, backbone))
    size = data.rendition[keys.PIXELS].shape[-1]
    grid = size // backbone.patch_size
    model = build_oce(cfg, spec.entities, backbone.feature_dim, grid * grid)
    loss_cfg = OCELossConfig(**OmegaConf.to_container(cfg.loss))
    train_cfg = TrainConfig(**OmegaConf.to_container(cfg.train))
    num_entities = len(spec.entities)

    generator = torch.Generator().manual_seed(train_cfg.seed)
    buffer = data.frames(cfg.batch_size, split="train")
    buffer.set_rng(generator)

    def loss_fn(model, batch):
        masks, labels = patch_targets(batch[dk.ENTITY_LABELS].long(), num_entities, backbone.patch_size)
        _, logits, recon = model(batch[FEATURES])
        return oce_loss(logits, recon, batch[FEATURES], masks, labels, loss_cfg)

    val_slots = data.slots(data.held_out_split)
    rows = torch.cat([s * data.episode_len + torch.arange(data.episode_len) for s in val_slots.tolist()])
    rows = rows[torch.linspace(0, len(rows) - 1, min(VAL_FRAMES, len(rows))).long()]
    val = data.gather(rows)
    _, val_labels = patch_targets(val[dk.ENTITY_LABELS].long(), num_entities, backbone.patch_size)

    def evaluate(step: int) -> dict:
        device = model_device(model)
        logits = torch.cat([model(val[FEATURES][i : i + 128].to(device))[1].cpu() for i in range(0, len(rows), 128)])
        ious = mask_iou(logits, val_labels, num_entities)
        return {"miou": float(ious.nanmean())} | {f"iou_{name}": float(v) for name, v in zip(spec.entities, ious)}

    logger = make_logger(cfg.logger.backend, out_dir, "oce", cfg.logger.mode)
    trainer = Trainer(model, loss_fn, buffer.sample, generator, train_cfg, out_dir, logger, evaluate)
    metrics = trainer.fit(resume=cfg.resume, run_config=cfg)
    result = {"stage": "oce", "task": data.task, "steps": trainer.step, "val_frames": len(rows), **metrics}
    if not trainer.dist.is_main:
        return result
    shown = torch.linspace(0, len(rows) - 1, min(6, len(rows))).long()  # spread over the validation frames
    with torch.no_grad():
        logits = model(val[FEATURES][shown].to(model_device(model)))[1].cpu()
    picture = mask_comparison(
        val[keys.PIXELS][shown].numpy(),
        entity_ids(logits),
        val_labels[shown].reshape(-1, grid, grid).numpy().astype("uint8"),
        spec.entities,
        scale=max(1, 192 // size),
    )
    picture.save(out_dir / "oce_masks.png")
    (out_dir / "metrics.json").write_text(json.dumps(result, indent=1))
    return result
