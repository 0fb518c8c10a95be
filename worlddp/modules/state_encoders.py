"""State encoders: observations -> the (N, d) states the world model, the contact head and the policies
work on. Each reads the keys it names (``in_key`` for the current frame, ``goal_key`` for the goal) and
has a ``slot_shape`` (N, d):

* ``SlotEncoder``: camera images -> OCE slots (frozen backbone + trained OCE), WorldDP;
* ``PatchEncoder``: camera images -> pooled backbone patches, DINO-WM and WorldDP "w/o OCE";
* ``LeWMEncoder``: camera images -> a trained LeWM's one-token state;
* ``EntityStateEncoder``: the env's ``entity_state`` -> normalised entity tokens, the entity-state track.
"""

from __future__ import annotations

from typing import Protocol

import torch
import torch.nn as nn
import torch.nn.functional as F

from worlddp.envs import keys
from worlddp.modules.lewm import LeWorldModel
from worlddp.modules.oce import ObjectCentricEncoder


class StateEncoder(Protocol):
    """What the policies need of a state encoder."""

    in_key: str
    goal_key: str

    @property
    def slot_shape(self) -> tuple[int, int]: ...

    def __call__(self, observation: torch.Tensor) -> torch.Tensor: ...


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


class LeWMEncoder(nn.Module):
    """(..., 3, H, W) uint8 images -> (..., 1, D): a trained LeWM's state (frozen, eval mode)."""

    in_key, goal_key = keys.PIXELS, keys.GOAL_PIXELS

    def __init__(self, model: LeWorldModel):
        super().__init__()
        self.model = model.eval().requires_grad_(False)

    @torch.no_grad()
    def forward(self, pixels: torch.Tensor) -> torch.Tensor:
        return self.model.embed(pixels)

    @property
    def slot_shape(self) -> tuple[int, int]:
        return 1, self.model.cfg.embed_dim


class EntityStateEncoder(nn.Module):
    """(..., E, 9) raw entity features (an env's ``entity_state``) -> (..., E, 9) normalised tokens."""

    in_key, goal_key = keys.ENTITY_STATE, keys.GOAL_ENTITY_STATE

    def __init__(self, mean: torch.Tensor, scale: torch.Tensor):
        super().__init__()
        self.register_buffer("mean", torch.as_tensor(mean, dtype=torch.float32))
        self.register_buffer("scale", torch.as_tensor(scale, dtype=torch.float32))

    @torch.no_grad()
    def forward(self, features: torch.Tensor) -> torch.Tensor:
        return (features.float() - self.mean) / self.scale

    def features(self, tokens: torch.Tensor) -> torch.Tensor:
        """The inverse of ``forward``: normalised tokens (..., E, 9) -> raw entity features (metres, ...)."""
        return tokens * self.scale + self.mean

    def project(self, tokens: torch.Tensor) -> torch.Tensor:
        """Tokens (..., E, 9) a model predicted, with the columns that never change in the data (the ones left
        unscaled: the background, the padding) put back to their value, 0: a world model's imagination leaves
        small values there, which a policy trained on real tokens has never seen."""
        return tokens.masked_fill(self.scale == 1.0, 0.0)

    @property
    def slot_shape(self) -> tuple[int, int]:
        return tuple(self.mean.shape)


def encoder_keys(encoder: nn.Module) -> tuple:
    """(observation key, goal key) an encoder reads: its ``in_key`` / ``goal_key``, else the env's images."""
    return getattr(encoder, "in_key", keys.PIXELS), getattr(encoder, "goal_key", keys.GOAL_PIXELS)
