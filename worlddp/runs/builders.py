"""Every trained model built from a run's config (and the state cache it trains on): what a training stage
trains and what a loader fills with the run's checkpoint are the same construction."""

from __future__ import annotations

from omegaconf import DictConfig, OmegaConf

from worlddp.modules.diffusion import DiffusionPolicy, DiffusionPolicyConfig
from worlddp.modules.dynamics import (
    ActionEncoder,
    ActionEncoderConfig,
    CDiT,
    CDiTConfig,
    ContactHead,
    ContactHeadConfig,
)
from worlddp.modules.lewm import LeWMConfig, LeWorldModel
from worlddp.modules.oce import ObjectCentricEncoder, OCEConfig
from worlddp.modules.pixel_decoder import PixelDecoder, PixelDecoderConfig
from worlddp.modules.world_model import WorldModel


def build_oce(cfg: DictConfig, entities: tuple[str, ...], feature_dim: int, num_patches: int) -> ObjectCentricEncoder:
    """The OCE of ``cfg.oce``, checked against the task and the backbone."""
    if cfg.oce.num_slots != len(entities):
        raise ValueError(
            f"oce.num_slots={cfg.oce.num_slots} but the task has {len(entities)} entities {entities}: "
            "one slot per entity (choose the oce config of the task)"
        )
    return ObjectCentricEncoder(
        OCEConfig(**OmegaConf.to_container(cfg.oce), feature_dim=feature_dim, num_patches=num_patches)
    )


def build_world_model(cfg: DictConfig, slot_card: dict) -> WorldModel:
    """The action encoder and CDiT of a run's config, sized by the slot cache it trains on."""
    dyn = cfg.dynamics
    return WorldModel(
        ActionEncoder(ActionEncoderConfig(**OmegaConf.to_container(cfg.action_encoder))),
        CDiT(
            CDiTConfig(
                num_slots=slot_card["num_slots"],
                slot_dim=slot_card["slot_dim"],
                latent_dim=cfg.action_encoder.latent_dim,
                depth=dyn.depth,
                heads=dyn.heads,
                mlp_ratio=dyn.mlp_ratio,
                max_context=dyn.n_frames - 1,
                hidden=dyn.get("hidden"),
            )
        ),
    )


def build_contact_head(cfg: DictConfig, in_dim: int, num_objects: int) -> ContactHead:
    head_cfg = ContactHeadConfig(input=cfg.contact.input, hidden=cfg.contact.hidden, num_objects=num_objects)
    return ContactHead(head_cfg, in_dim=in_dim)


def build_policy(cfg: DictConfig, slot_card: dict) -> DiffusionPolicy:
    """The diffusion policy of ``cfg.policy``, sized by the slot cache it trains on."""
    p = cfg.policy
    return DiffusionPolicy(
        DiffusionPolicyConfig(
            num_slots=slot_card["num_slots"],
            slot_dim=slot_card["slot_dim"],
            horizon=p.horizon,
            hidden=p.hidden,
            depth=p.depth,
            heads=p.heads,
            dropout=p.dropout,
            train_steps=p.train_steps,
            inference_steps=p.inference_steps,
        ),
        ema_decay=p.ema_decay,
    )


def build_lewm(cfg: DictConfig) -> LeWorldModel:
    return LeWorldModel(
        LeWMConfig(**OmegaConf.to_container(cfg.lewm)),
        ActionEncoder(ActionEncoderConfig(**OmegaConf.to_container(cfg.action_encoder))),
    )


def build_subgoal_model(cfg: DictConfig, slot_card: dict) -> DiffusionPolicy:
    """The subgoal generator: the DP's denoiser over the N slot tokens (d each), not causal."""
    s, n, d = cfg.subgoals, slot_card["num_slots"], slot_card["slot_dim"]
    return DiffusionPolicy(
        DiffusionPolicyConfig(
            num_slots=n,
            slot_dim=d,
            horizon=n,
            hidden=s.hidden,
            depth=s.depth,
            heads=s.heads,
            dropout=s.dropout,
            train_steps=s.train_steps,
            inference_steps=s.inference_steps,
            sample_dim=d,
            causal=False,
        ),
        ema_decay=s.ema_decay,
    )


def build_pixel_decoder(cfg: DictConfig, slot_card: dict, image_size: int) -> PixelDecoder:
    """The pixel decoder of ``cfg.pixel_decoder``, from the states of a cache to its rendition's images."""
    d = cfg.pixel_decoder
    return PixelDecoder(
        PixelDecoderConfig(
            num_slots=slot_card["num_slots"],
            slot_dim=slot_card["slot_dim"],
            image_size=image_size,
            patch_size=d.patch_size,
            hidden=d.hidden,
            depth=d.depth,
            heads=d.heads,
        )
    )
