"""Loading a trained diffusion policy with the encoder and image settings it was trained with."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from worlddp.data.slots import SLOT_CARD, SLOT_DIR
from worlddp.data.storage import RENDITION_CARD, RENDITIONS, load_card, read_json
from worlddp.modules.diffusion import DiffusionPolicy
from worlddp.policy.encoder import SlotEncoder, load_slot_encoder
from worlddp.train.policy_stage import build_policy
from worlddp.train.trainer import load_run, run_config


@dataclass
class TrainedPolicy:
    task: str
    policy: DiffusionPolicy
    encoder: SlotEncoder
    image_size: int  # the rendition the OCE was trained on: evaluation envs must render the same
    look: str


def load_trained_policy(run: str | Path) -> TrainedPolicy:
    """A ``stage=policy`` run, its slot cache's OCE run, and that run's rendition."""
    cfg = run_config(run)
    slot_card = read_json(Path(cfg.data) / SLOT_DIR / cfg.slots / SLOT_CARD)
    _, policy = load_run(run, lambda c: build_policy(c, slot_card), "policy")
    oce_run = slot_card["source"]["run"]
    oce_cfg = run_config(oce_run)
    rendition = read_json(Path(oce_cfg.data) / RENDITIONS / oce_cfg.rendition / RENDITION_CARD)["source"]
    task = load_card(cfg.data)["task"]
    return TrainedPolicy(task, policy.requires_grad_(False), load_slot_encoder(oce_run), rendition["image_size"], rendition["look"])
