"""Loading a trained diffusion policy with the encoder and image settings it was trained with."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import torch.nn as nn

from worlddp.data.slots import run_slot_card
from worlddp.data.storage import load_card
from worlddp.modules.diffusion import DiffusionPolicy
from worlddp.policy.encoder import load_state_encoder
from worlddp.train.policy_stage import build_policy
from worlddp.train.trainer import load_run, run_config


@dataclass
class TrainedPolicy:
    task: str
    policy: DiffusionPolicy
    encoder: nn.Module  # observations -> the states it was trained on (a SlotEncoder, PatchEncoder or EntityStateEncoder)
    image_size: int | None  # the rendition the OCE was trained on: evaluation envs must render the same (None: no images)
    look: str | None


def load_trained_policy(run: str | Path) -> TrainedPolicy:
    """A ``stage=policy`` run, the encoder of its state cache (OCE slots or patches) and its rendition."""
    cfg = run_config(run, "policy")
    slot_card = run_slot_card(cfg)
    _, policy = load_run(run, lambda c: build_policy(c, slot_card), "policy")
    encoder, image_size, look = load_state_encoder(cfg.data, slot_card)
    task = load_card(cfg.data)["task"]
    return TrainedPolicy(task, policy.requires_grad_(False), encoder, image_size, look)
