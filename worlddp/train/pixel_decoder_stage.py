"""``stage=pixel_decoder``: train a decoder from cached states (OCE slots, or patch states) to the frames
of the rendition they were made from, the encoder frozen (it made the cache). Validation: the PSNR of
decoded held-out frames, beside the PSNR of the mean training image (the baseline a decoder must beat).
"""

from __future__ import annotations

from pathlib import Path

import torch
import torch.nn.functional as F
from omegaconf import DictConfig, OmegaConf

from worlddp.data.dataset import PlayData
from worlddp.data.slots import open_slots, run_slot_card
from worlddp.data.windows import VAL_BATCHES, fixed_batches
from worlddp.envs import keys
from worlddp.modules.oce import SLOTS
from worlddp.modules.pixel_decoder import psnr
from worlddp.runs.builders import build_pixel_decoder
from worlddp.runs.loaders import cache_rendition
from worlddp.train.trainer import TrainConfig, Trainer, make_logger
from worlddp.train.world_model_stage import finish_run

MEAN_IMAGE_BATCHES = 16  # training batches the mean image comes from


def unit_pixels(frames) -> torch.Tensor:
    """(B, 3, H, W) uint8 -> float in [0, 1]."""
    return frames[keys.PIXELS].float() / 255


def train_pixel_decoder(cfg: DictConfig, out_dir: Path) -> dict:
    if not cfg.slots:
        raise ValueError("stage=pixel_decoder needs slots=NAME, the slot (or patch) cache whose states it decodes")
    slot_card = run_slot_card(cfg)
    data = PlayData(cfg.data, rendition=cache_rendition(slot_card))
    data.join(open_slots(cfg.data, cfg.slots))
    model = build_pixel_decoder(cfg, slot_card, data.rendition[keys.PIXELS].shape[-1])
    train_cfg = TrainConfig(**OmegaConf.to_container(cfg.train))
    generator = torch.Generator().manual_seed(train_cfg.seed)
    fitting = fixed_batches(data.frames(cfg.batch_size, split="train"), seed=7, count=MEAN_IMAGE_BATCHES)
    mean_image = torch.cat([unit_pixels(b) for b in fitting]).mean(0)  # (3, H, W)
    buffer = data.frames(cfg.batch_size, split="train")
    buffer.set_rng(generator)
    val = fixed_batches(data.frames(cfg.batch_size, split=data.held_out_split), seed=1)

    def loss_fn(model, frames):
        return {"loss": F.mse_loss(model(frames[SLOTS]), unit_pixels(frames))}

    @torch.no_grad()
    def evaluate(step: int) -> dict:
        device = next(model.parameters()).device
        decoded = sum(F.mse_loss(model(f[SLOTS].to(device)).cpu(), unit_pixels(f)).item() for f in val) / len(val)
        baseline = sum(F.mse_loss(mean_image.expand_as(unit_pixels(f)), unit_pixels(f)).item() for f in val) / len(val)
        return {"psnr": psnr(decoded), "psnr_mean_image": psnr(baseline)}

    logger = make_logger(cfg.logger.backend, out_dir, "pixel_decoder", cfg.logger.mode)
    trainer = Trainer(model, loss_fn, buffer.sample, generator, train_cfg, out_dir, logger, evaluate)
    extra = {
        "task": data.task,
        "slots": cfg.slots,
        "rendition": data.rendition_name,
        "val_frames": VAL_BATCHES * cfg.batch_size,
    }
    return finish_run(trainer, cfg, out_dir, "pixel_decoder", extra)
