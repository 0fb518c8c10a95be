"""Patch-state cache: the frozen backbone's patch features, pooled on their grid, as the states of the
patch-level baselines (DINO-WM, and WorldDP "w/o OCE").

It is written in the slot-cache format (``DIR/slots/patches<pool>-<feature cache>/``, ``slots`` (P', D)
float32, ``slots.json`` with ``num_slots`` = P' tokens and ``slot_dim`` = D), so the dynamics, contact
and policy stages train on it unchanged (``slots=patches...``). Its card's source says it holds patches,
which backbone and pooling made them, and from which rendition: ``load_state_encoder`` rebuilds the
same map from camera images at run time.
"""

from __future__ import annotations

from pathlib import Path

import torch
import torch.nn as nn
import torch.nn.functional as F
from tensordict import TensorDict
from tqdm import tqdm

from worlddp.data.dataset import PlayData
from worlddp.data.features import cache_identity, cache_name, open_features
from worlddp.data.slots import SLOT_CARD, SLOT_DIR
from worlddp.data.storage import DerivedColumns
from worlddp.envs import keys
from worlddp.modules.backbones import FEATURES, make_backbone
from worlddp.modules.oce import SLOTS

PATCHES = "patches"  # the ``kind`` of a patch-state cache's source


def pool_patches(features: torch.Tensor, pool: int) -> torch.Tensor:
    """(..., g*g, D) patch features -> (..., (g/pool)^2, D) averages over pool x pool blocks of the grid."""
    *lead, p, d = features.shape
    grid = int(round(p**0.5))
    if grid * grid != p or grid % pool:
        raise ValueError(f"cannot pool a {p}-patch grid by {pool}: the grid side must be a multiple of the pool")
    x = features.reshape(-1, grid, grid, d).permute(0, 3, 1, 2)  # (B, D, g, g)
    x = F.avg_pool2d(x, pool)  # (B, D, g/pool, g/pool)
    return x.flatten(2).transpose(1, 2).reshape(*lead, -1, d)


class PatchEncoder(nn.Module):
    """(..., 3, H, W) uint8 images -> (..., P', D) pooled patch features, as the cache holds them (the
    features go through float16, as the feature cache stores them)."""

    in_key, goal_key = keys.PIXELS, keys.GOAL_PIXELS

    def __init__(self, backbone: nn.Module, pool: int, num_tokens: int):
        super().__init__()
        self.backbone, self.pool, self.num_tokens = backbone.requires_grad_(False), pool, num_tokens

    @torch.no_grad()
    def forward(self, pixels: torch.Tensor) -> torch.Tensor:
        lead = pixels.shape[:-3]
        features = self.backbone(pixels.reshape(-1, *pixels.shape[-3:])).half().float()  # (B, P, D)
        return pool_patches(features, self.pool).reshape(*lead, *self.slot_shape)

    @property
    def slot_shape(self) -> tuple[int, int]:
        return self.num_tokens, self.backbone.feature_dim


def encode_patch_states(root: str | Path, rendition: str, backbone, pool: int, weights: str | None = None, progress: bool = True) -> Path:
    """Write the pooled patch features of every stored frame (from the feature cache of ``rendition`` and
    ``backbone``, loaded from ``weights``); returns the cache dir."""
    root = Path(root)
    data = PlayData(root)
    features = open_features(root, rendition, backbone)
    identity = cache_identity(rendition, backbone)
    source = {"kind": PATCHES, "pool": pool, "weights": weights, **identity}
    grid = int(round(features[FEATURES].shape[1] ** 0.5))
    if grid % pool:
        raise ValueError(f"pool={pool} does not divide the {grid} x {grid} patch grid of {rendition}: use a divisor of {grid}")
    num_tokens = (grid // pool) ** 2
    directory = root / SLOT_DIR / f"{PATCHES}{pool}-{cache_name(identity)}"
    length = data.episode_len
    cache = DerivedColumns(
        directory, SLOT_CARD, source, data.card["collection"]["episodes"], length, num_slots=num_tokens, slot_dim=backbone.feature_dim,
    )
    for slot in tqdm(cache.pending(len(data.episode_ids)), desc=f"encode {directory.name}", unit="ep", disable=not progress):
        rows = features[FEATURES][slot * length : (slot + 1) * length].float()
        cache.commit(slot, TensorDict({SLOTS: pool_patches(rows, pool)}, batch_size=[length]))
    return directory


def load_patch_encoder(source: dict, num_tokens: int) -> PatchEncoder:
    """The backbone and pooling a patch-state cache was made with (its weights checked by checksum)."""
    backbone = make_backbone(source["backbone"], source["patch_size"], source["weights"])
    if backbone.checksum != source["checksum"]:
        raise ValueError(f"the backbone weights {source['weights']} (checksum {backbone.checksum}) are not the ones the patch states were made with ({source['checksum']})")
    return PatchEncoder(backbone.module, source["pool"], num_tokens).eval()
