"""The Object-Centric Encoder (paper Section 3.1): slot attention over frozen patch features with one
learned slot per entity, a per-slot decoder, and its loss (reconstruction + Tversky mask loss).

Slot n always stands for entity n of the task (0 robot, 1 background, 2.. objects): the mask loss
supervises slot n with entity n's mask, and the planner's cost and the contact head index object slots.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F
from tensordict.nn import TensorDictModule

from worlddp.envs.masks import PATCH_COVERAGE_THRESHOLD, labels_to_masks, patch_coverage
from worlddp.modules.backbones import FEATURES

SLOTS = "slots"  # (N, d)


def entity_ids(mask_logits: torch.Tensor) -> np.ndarray:
    """(B, N, P) mask logits -> (B, g, g) uint8: the most likely entity of each patch of the g x g grid."""
    grid = int(round(mask_logits.shape[-1] ** 0.5))
    return mask_logits.argmax(1).reshape(-1, grid, grid).cpu().numpy().astype("uint8")


MASK_LOGITS = "mask_logits"  # (N, P)
RECONSTRUCTION = "reconstruction"  # (P, D)


@dataclass(frozen=True)
class OCEConfig:
    """Sizes of the OCE (paper Table: slots 3/5/7, slot dim 64/128/1024, corrector hidden 128,
    decoder 3 layers x 384)."""

    num_slots: int = 3
    slot_dim: int = 64
    feature_dim: int = 384
    num_patches: int = 256
    attention_dim: int = 128  # "Slot Corrector hidden dim"
    iterations: int = 3
    decoder_layers: int = 3
    decoder_hidden: int = 384
    mlp_ratio: int = 4  # the corrector's residual MLP


class SlotCorrector(nn.Module):
    """Slot attention (Locatello et al.) with learned, entity-bound initial slots.

    Queries come from the slots, keys and values from the features; the softmax runs over slots (slots
    compete for patches); updates are attention-weighted means of the values, fed to a GRU, then a
    residual MLP. (The paper's text swaps queries and keys; the standard form is meant.)
    """

    def __init__(self, cfg: OCEConfig):
        super().__init__()
        self.cfg = cfg
        self.initial_slots = nn.Parameter(torch.randn(1, cfg.num_slots, cfg.slot_dim) * cfg.slot_dim**-0.5)
        self.norm_features = nn.LayerNorm(cfg.feature_dim)
        self.norm_slots = nn.LayerNorm(cfg.slot_dim)
        self.to_q = nn.Linear(cfg.slot_dim, cfg.attention_dim, bias=False)
        self.to_k = nn.Linear(cfg.feature_dim, cfg.attention_dim, bias=False)
        self.to_v = nn.Linear(cfg.feature_dim, cfg.attention_dim, bias=False)
        self.gru = nn.GRUCell(cfg.attention_dim, cfg.slot_dim)
        hidden = cfg.mlp_ratio * cfg.slot_dim
        self.mlp = nn.Sequential(
            nn.LayerNorm(cfg.slot_dim), nn.Linear(cfg.slot_dim, hidden), nn.GELU(), nn.Linear(hidden, cfg.slot_dim)
        )

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        batch = features.shape[0]
        features = self.norm_features(features)
        k, v = self.to_k(features), self.to_v(features)  # (B, P, a)
        slots = self.initial_slots.expand(batch, -1, -1)
        for _ in range(self.cfg.iterations):
            q = self.to_q(self.norm_slots(slots))  # (B, N, a)
            attn = torch.softmax(q @ k.transpose(1, 2) * self.cfg.attention_dim**-0.5, dim=1)  # (B, N, P)
            weights = (attn + 1e-8) / (attn + 1e-8).sum(dim=-1, keepdim=True)
            updates = weights @ v  # (B, N, a)
            slots = self.gru(updates.reshape(-1, updates.shape[-1]), slots.reshape(-1, slots.shape[-1]))
            slots = slots.reshape(batch, self.cfg.num_slots, self.cfg.slot_dim)
            slots = slots + self.mlp(slots)
        return slots


class SlotDecoder(nn.Module):
    """Per-slot MLP decoder: slot + patch position -> (patch feature, mask logit); the masks are a
    softmax over slots and the reconstruction their mask-weighted sum (DINOSAUR's decoder)."""

    def __init__(self, cfg: OCEConfig):
        super().__init__()
        self.cfg = cfg
        self.position = nn.Parameter(torch.randn(1, 1, cfg.num_patches, cfg.slot_dim) * 0.02)
        layers, width = [], cfg.slot_dim
        for _ in range(cfg.decoder_layers):
            layers += [nn.Linear(width, cfg.decoder_hidden), nn.ReLU()]
            width = cfg.decoder_hidden
        self.mlp = nn.Sequential(*layers, nn.Linear(width, cfg.feature_dim + 1))

    def forward(self, slots: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x = slots[:, :, None] + self.position  # (B, N, P, d)
        out = self.mlp(x)
        per_slot, mask_logits = out[..., :-1], out[..., -1]  # (B, N, P, D), (B, N, P)
        masks = torch.softmax(mask_logits, dim=1)
        reconstruction = (masks[..., None] * per_slot).sum(dim=1)  # (B, P, D)
        return mask_logits, reconstruction


class ObjectCentricEncoder(nn.Module):
    """features (B, P, D) -> slots (B, N, d), mask logits (B, N, P), reconstruction (B, P, D)."""

    def __init__(self, cfg: OCEConfig):
        super().__init__()
        self.cfg = cfg
        self.corrector = SlotCorrector(cfg)
        self.decoder = SlotDecoder(cfg)

    def forward(self, features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        if features.shape[-2:] != (self.cfg.num_patches, self.cfg.feature_dim):
            raise ValueError(
                f"the OCE was built for {self.cfg.num_patches} patches of {self.cfg.feature_dim} features, got "
                f"{tuple(features.shape[-2:])}; its num_patches/feature_dim must match the backbone and image size"
            )
        lead = features.shape[:-2]
        flat = features.reshape(-1, *features.shape[-2:]).float()
        slots = self.corrector(flat)
        mask_logits, reconstruction = self.decoder(slots)
        return (
            slots.reshape(*lead, *slots.shape[1:]),
            mask_logits.reshape(*lead, *mask_logits.shape[1:]),
            reconstruction.reshape(*lead, *reconstruction.shape[1:]),
        )

    @torch.no_grad()
    def entity_map(self, slots: torch.Tensor) -> np.ndarray:
        """(..., N, d) slots -> (..., g, g) uint8: the entity the decoder reads at each patch."""
        lead = slots.shape[:-2]
        mask_logits, _ = self.decoder(
            slots.reshape(-1, *slots.shape[-2:]).to(self.decoder.position.device)
        )  # (B, N, P)
        ids = entity_ids(mask_logits)
        return ids.reshape(*lead, *ids.shape[1:])


def make_oce(cfg: OCEConfig) -> TensorDictModule:
    return TensorDictModule(
        ObjectCentricEncoder(cfg), in_keys=[FEATURES], out_keys=[SLOTS, MASK_LOGITS, RECONSTRUCTION]
    )


def tversky_loss(
    masks: torch.Tensor,
    targets: torch.Tensor,
    alpha: float = 0.99,
    beta: float = 0.01,
    eps: float = 1e-6,
    temperature: float = 0.2,
) -> torch.Tensor:
    """The paper's Tversky loss with inverse-size weighting.

    ``masks`` (B, N, P) predicted probabilities, ``targets`` (B, N, P) in {0, 1}. Per (frame, entity):
    tv = 1 - (TP + eps) / (TP + alpha FN + beta FP + eps); each present entity weighs
    (1 / size)^temperature with size its target patch count, weights normalised to sum 1 over the batch.
    """
    targets = targets.float()
    tp = (masks * targets).sum(-1)
    fn = ((1 - masks) * targets).sum(-1)
    fp = (masks * (1 - targets)).sum(-1)
    tv = 1 - (tp + eps) / (tp + alpha * fn + beta * fp + eps)  # (B, N)
    size = targets.sum(-1)
    weights = (size > 0).float() * size.clamp(min=1).reciprocal() ** temperature
    return (weights * tv).sum() / weights.sum().clamp(min=eps)


@dataclass(frozen=True)
class OCELossConfig:
    """``tversky_weight`` is the paper's lambda_oce (1). ``ce_weight`` adds a cross-entropy between the
    masks and each patch's label (``patch_targets``): not in the paper, but without it the background slot's mask
    collapses within ~50 steps on CPU-scale data (see notes/models.md); 0 gives the paper's loss."""

    tversky_weight: float = 1.0
    ce_weight: float = 1.0


def oce_loss(
    mask_logits: torch.Tensor,
    reconstruction: torch.Tensor,
    features: torch.Tensor,
    patch_masks: torch.Tensor,
    patch_labels: torch.Tensor,
    cfg: OCELossConfig = OCELossConfig(),
) -> dict[str, torch.Tensor]:
    """Terms of the OCE loss; ``patch_masks`` (B, N, P) and ``patch_labels`` (B, P) from ``patch_targets``."""
    mse = F.mse_loss(reconstruction, features.float())
    tversky = tversky_loss(torch.softmax(mask_logits, dim=1), patch_masks)
    ce = F.cross_entropy(mask_logits, patch_labels.long())
    total = mse + cfg.tversky_weight * tversky + cfg.ce_weight * ce
    return {"loss": total, "loss_mse": mse.detach(), "loss_tversky": tversky.detach(), "loss_ce": ce.detach()}


def patch_targets(labels: torch.Tensor, num_entities: int, patch_size: int) -> tuple[torch.Tensor, torch.Tensor]:
    """(B, H, W) entity ids -> patch masks (B, N, P) and one label per patch (B, P), both by the paper's
    15 % rule: a patch is assigned to an object that covers more than 15 % of it (the most covering
    one if several do), else to the robot if it covers more than 15 %, else to the background."""
    coverage = patch_coverage(labels_to_masks(labels, num_entities), patch_size)  # (B, N, P)
    masks = coverage > PATCH_COVERAGE_THRESHOLD
    priority = torch.tensor(
        [1.0, 0.0] + [2.0] * (num_entities - 2), device=labels.device
    )  # objects > robot > background
    score = torch.where(masks, priority[:, None] + coverage, coverage - 1.0)  # eligible entities first
    return masks, score.argmax(dim=1)


def mask_iou(mask_logits: torch.Tensor, patch_labels: torch.Tensor, num_entities: int) -> torch.Tensor:
    """(N,) IoU per entity between the argmax of the predicted masks and the patch labels."""
    predicted = mask_logits.argmax(dim=1)
    ious = []
    for entity in range(num_entities):
        p, g = predicted == entity, patch_labels == entity
        union = (p | g).sum()
        ious.append((p & g).sum() / union if union > 0 else torch.tensor(float("nan")))
    return torch.stack(ious)
