"""LeWM baseline (Maes et al., "LeWorldModel"): a pixel encoder trained jointly with its predictor, kept
from collapsing by SIGReg instead of a frozen backbone or a stop-gradient.

The encoder is a ViT (DINOv2's layout, random init, no layer scale) whose mean patch token goes through a
BatchNorm MLP projector to one embedding per frame; the state is that embedding as a single token, so the
predictor is the framework's CDiT over one token with the framework's action encoder (LeWM's own
predictor is an autoregressive transformer with AdaLN action conditioning: the same shape of model).
The loss is the next-embedding MSE plus ``sigreg_weight`` x SIGReg of each time step's embeddings.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn as nn
import torch.nn.functional as F

from worlddp.modules.backbones import DinoV2
from worlddp.modules.dynamics import ActionEncoder, CDiT, CDiTConfig


@dataclass(frozen=True)
class LeWMConfig:
    """Defaults: LeWM's Cube-Single model (ViT-tiny/14 at 224 px, 192-d embedding, 2048-wide projector,
    predictor depth 6 with 16 heads, 3 frames of history, SIGReg weight 0.09 over 1024 projections
    with 17 knots); frames 25 env steps apart (the WorldDP appendix's action chunks)."""

    image_size: int = 224
    patch_size: int = 14
    embed_dim: int = 192
    encoder_depth: int = 12
    encoder_heads: int = 3
    projector_hidden: int = 2048
    predictor_depth: int = 6
    predictor_heads: int = 16
    mlp_ratio: float = 4.0
    history: int = 3
    stride: int = 25
    sigreg_weight: float = 0.09
    sigreg_projections: int = 1024
    sigreg_knots: int = 17


def sigreg(embeddings: torch.Tensor, projections: int, knots: int, t_max: float = 3.0) -> torch.Tensor:
    """SIGReg (LeJEPA): the Epps-Pulley statistic of ``embeddings`` (B, D) along random unit directions,
    averaged over ``projections`` directions. Per direction, N * integral over t in [-t_max, t_max] of
    |ECF(t) - exp(-t^2 / 2)|^2 exp(-t^2 / 2) dt: zero in expectation only for N(0, 1) projections, so the
    embeddings are pushed towards an isotropic Gaussian (no collapse)."""
    n, d = embeddings.shape
    directions = F.normalize(torch.randn(d, projections, device=embeddings.device), dim=0)  # (D, K)
    x = embeddings @ directions  # (B, K)
    t = torch.linspace(0.0, t_max, knots, device=embeddings.device)  # the integrand is even: [0, t_max], doubled
    tx = x[..., None] * t  # (B, K, T)
    gauss = torch.exp(-0.5 * t**2)
    error = (tx.cos().mean(0) - gauss).pow(2) + tx.sin().mean(0).pow(2)  # (K, T)
    statistic = 2 * torch.trapezoid(error * gauss, t, dim=-1) * n  # (K,)
    return statistic.mean()


class LeWorldModel(nn.Module):
    """Pixel encoder + projector, action encoder (``encoder``, as ``WorldModel``) and one-token CDiT
    (``dynamics``). ``embed(pixels (..., 3, H, W)) -> (..., 1, D)``."""

    def __init__(self, cfg: LeWMConfig, action_encoder: ActionEncoder):
        super().__init__()
        if cfg.image_size % cfg.patch_size:
            raise ValueError(f"lewm.image_size={cfg.image_size} must be a multiple of lewm.patch_size={cfg.patch_size}")
        self.cfg = cfg
        self.vit = DinoV2(
            cfg.embed_dim, cfg.encoder_depth, cfg.encoder_heads, cfg.patch_size, cfg.image_size // cfg.patch_size
        )
        for block in self.vit.blocks:  # a plain ViT from scratch: no layer scale
            block.ls1.gamma.data.fill_(1.0)
            block.ls2.gamma.data.fill_(1.0)
        hidden = cfg.projector_hidden
        self.projector = nn.Sequential(
            nn.Linear(cfg.embed_dim, hidden), nn.BatchNorm1d(hidden), nn.GELU(), nn.Linear(hidden, cfg.embed_dim)
        )
        self.encoder = action_encoder
        self.dynamics = CDiT(
            CDiTConfig(
                num_slots=1,
                slot_dim=cfg.embed_dim,
                latent_dim=action_encoder.cfg.latent_dim,
                depth=cfg.predictor_depth,
                heads=cfg.predictor_heads,
                mlp_ratio=cfg.mlp_ratio,
                max_context=cfg.history,
            )
        )

    def embed(self, pixels: torch.Tensor) -> torch.Tensor:
        lead = pixels.shape[:-3]
        tokens = self.vit(pixels.reshape(-1, *pixels.shape[-3:]))  # (B, P, D)
        return self.projector(tokens.mean(1)).reshape(*lead, 1, self.cfg.embed_dim)

    def loss(self, pixels: torch.Tensor, latents: torch.Tensor, gaps: torch.Tensor) -> dict[str, torch.Tensor]:
        """Frames (B, n, 3, H, W) and the moves between them, latents (B, n - 1, A) and gaps (B, n - 1)."""
        emb = self.embed(pixels)  # (B, n, 1, D)
        predicted = self.dynamics(emb[:, :-1], latents, gaps)  # (B, n - 1, 1, D): teacher forcing
        prediction = F.mse_loss(predicted, emb[:, 1:])
        regulariser = torch.stack(
            [sigreg(emb[:, t, 0], self.cfg.sigreg_projections, self.cfg.sigreg_knots) for t in range(emb.shape[1])]
        ).mean()
        return {
            "loss": prediction + self.cfg.sigreg_weight * regulariser,
            "prediction": prediction,
            "sigreg": regulariser,
        }
