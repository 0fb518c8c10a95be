"""``TrainedPolicy``: a trained diffusion policy with the state encoder and image settings it was trained
with (``worlddp.runs.loaders.load_trained_policy`` makes one)."""

from __future__ import annotations

from dataclasses import dataclass

import torch.nn as nn

from worlddp.modules.diffusion import DiffusionPolicy


@dataclass
class TrainedPolicy:
    task: str
    policy: DiffusionPolicy
    encoder: (
        nn.Module
    )  # observations -> the states it was trained on (a SlotEncoder, PatchEncoder or EntityStateEncoder)
    image_size: (
        int | None
    )  # the rendition the OCE was trained on: evaluation envs must render the same (None: no images)
    look: str | None
