"""``SlotEncoder``: camera images to slots with a frozen backbone and a trained OCE (what the policies
see at run time; training reads the same slots from the caches)."""

from __future__ import annotations

from pathlib import Path

import torch
import torch.nn as nn

from worlddp.data.slots import load_oce_run
from worlddp.modules.oce import ObjectCentricEncoder


class SlotEncoder(nn.Module):
    """(..., 3, H, W) uint8 images -> (..., N, d) slots."""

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
