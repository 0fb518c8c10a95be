"""Entity masks: label maps to one-hot masks, and the paper's downsampling to a patch grid."""

from __future__ import annotations

import torch
import torch.nn.functional as F

PATCH_COVERAGE_THRESHOLD = 0.15


def labels_to_masks(labels: torch.Tensor, num_entities: int) -> torch.Tensor:
    """(..., H, W) integer entity ids -> (..., E, H, W) bool masks, one channel per entity."""
    ids = torch.arange(num_entities, device=labels.device).view(num_entities, 1, 1)
    return labels.unsqueeze(-3) == ids


def patch_coverage(masks: torch.Tensor, patch_size: int) -> torch.Tensor:
    """(..., E, H, W) entity masks -> (..., E, P) fraction of each patch that each entity covers.

    Patches are numbered row-major, P = (H / patch_size) * (W / patch_size)."""
    *lead, num_entities, height, width = masks.shape
    if height % patch_size or width % patch_size:
        raise ValueError(
            f"mask size {height}x{width} is not a multiple of the patch size {patch_size}; "
            f"render at a multiple of {patch_size} (e.g. image_size={patch_size * max(1, height // patch_size)})"
        )
    flat = masks.reshape(-1, num_entities, height, width).float()
    coverage = F.avg_pool2d(flat, kernel_size=patch_size, stride=patch_size)  # (B, E, H/p, W/p)
    return coverage.reshape(*lead, num_entities, -1)


def masks_to_patches(masks: torch.Tensor, patch_size: int, threshold: float = PATCH_COVERAGE_THRESHOLD) -> torch.Tensor:
    """Downsample (..., E, H, W) entity masks to (..., E, P) patch masks by the paper's rule.

    A patch belongs to an entity when that entity covers more than ``threshold`` (15 %) of its area, so
    a patch may belong to several entities (a cube on the floor: cube and background).
    """
    return patch_coverage(masks, patch_size) > threshold
