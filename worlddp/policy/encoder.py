"""State encoders at run time: ``SlotEncoder`` (camera images to slots with a frozen backbone and a trained
OCE; training reads the same slots from the caches), and the loader of whichever encoder made a state
cache (slots, patches or entity tokens)."""

from __future__ import annotations

from pathlib import Path

import torch
import torch.nn as nn

from worlddp.data.entity_states import is_entity_cache, load_entity_encoder
from worlddp.data.patch_states import PATCHES, load_patch_encoder
from worlddp.data.slots import load_oce_run
from worlddp.data.storage import RENDITION_CARD, RENDITIONS, read_json
from worlddp.envs import keys
from worlddp.modules.oce import ObjectCentricEncoder
from worlddp.train.trainer import run_config


class SlotEncoder(nn.Module):
    """(..., 3, H, W) uint8 images -> (..., N, d) slots."""

    in_key, goal_key = keys.PIXELS, keys.GOAL_PIXELS

    def __init__(self, backbone: nn.Module, oce: ObjectCentricEncoder):
        super().__init__()
        self.backbone, self.oce = backbone.requires_grad_(False), oce.requires_grad_(False)

    @torch.no_grad()
    def forward(self, pixels: torch.Tensor) -> torch.Tensor:
        lead = pixels.shape[:-3]
        features = self.backbone(pixels.reshape(-1, *pixels.shape[-3:]))  # (B, P, D)
        return self.oce(features)[0].reshape(*lead, *self.slot_shape)

    @property
    def slot_shape(self) -> tuple[int, int]:
        return self.oce.cfg.num_slots, self.oce.cfg.slot_dim


def load_slot_encoder(oce_run: str | Path) -> SlotEncoder:
    """The backbone and OCE of a ``stage=oce`` run, frozen, in eval mode."""
    _, oce, backbone, _ = load_oce_run(oce_run)
    return SlotEncoder(backbone.module, oce).eval()


def encoder_keys(encoder: nn.Module) -> tuple:
    """(observation key, goal key) an encoder reads: its ``in_key`` / ``goal_key``, else the env's images."""
    return getattr(encoder, "in_key", keys.PIXELS), getattr(encoder, "goal_key", keys.GOAL_PIXELS)


def is_patch_cache(slot_card: dict) -> bool:
    """Whether a state cache holds pooled patch features (no object tokens) rather than OCE slots."""
    return slot_card["source"].get("kind") == PATCHES


def load_state_encoder(data: str | Path, slot_card: dict) -> tuple[nn.Module, int | None, str | None]:
    """(observations -> the states of a cache, its rendition's image size, its look) for a slot, patch or
    entity cache of the dataset ``data``: evaluation envs must render what the states were made from
    (entity tokens: nothing, size and look None)."""
    if is_entity_cache(slot_card):
        return load_entity_encoder(slot_card["source"]), None, None
    if is_patch_cache(slot_card):
        encoder, rendition = load_patch_encoder(slot_card["source"], slot_card["num_slots"]), slot_card["source"]["rendition"]
    else:
        oce_run = slot_card["source"]["run"]
        encoder, rendition, data = load_slot_encoder(oce_run), run_config(oce_run).rendition, run_config(oce_run).data
    source = read_json(Path(data) / RENDITIONS / rendition / RENDITION_CARD)["source"]
    return encoder, source["image_size"], source["look"]
