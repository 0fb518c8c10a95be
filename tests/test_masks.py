"""Label maps to masks, and the 15 % patch rule."""

from __future__ import annotations

import pytest
import torch

from worlddp.envs import labels_to_masks, masks_to_patches


def test_labels_to_masks_is_one_hot():
    labels = torch.tensor([[0, 1], [2, 2]], dtype=torch.uint8)
    masks = labels_to_masks(labels, 3)
    assert masks.shape == (3, 2, 2) and masks.dtype == torch.bool
    assert (masks.sum(0) == 1).all()
    assert masks[2].tolist() == [[False, False], [True, True]]


def test_patch_rule_threshold_is_fifteen_percent():
    # one 10x10 patch per column: entity 0 covers 15 px (15 %) of patch 0 and 16 px (16 %) of patch 1
    masks = torch.zeros(2, 10, 20, dtype=torch.bool)
    masks[0, 0, 0:10] = True
    masks[0, 1, 0:5] = True  # 15 pixels in patch 0
    masks[0, 0, 10:20] = True
    masks[0, 1, 10:16] = True  # 16 pixels in patch 1
    masks[1] = ~masks[0]
    patches = masks_to_patches(masks, patch_size=10)
    assert patches.shape == (2, 2)
    assert patches[0].tolist() == [False, True]
    assert patches[1].tolist() == [True, True], "a patch can belong to several entities"


def test_patch_rule_keeps_leading_dims_and_row_major_order():
    masks = torch.zeros(4, 3, 28, 28, dtype=torch.bool)
    masks[:, 2, 14:, :14] = True  # bottom-left patch of a 2x2 grid
    patches = masks_to_patches(masks, patch_size=14)
    assert patches.shape == (4, 3, 4)
    assert patches[0, 2].tolist() == [False, False, True, False]


def test_patch_rule_names_a_size_mismatch():
    with pytest.raises(ValueError, match="not a multiple of the patch size 14"):
        masks_to_patches(torch.zeros(3, 64, 64, dtype=torch.bool), patch_size=14)
