"""``PixelDecoder``: a frame's state tokens (OCE slots, or any (N, d) states of the world model) -> an RGB
image, to show what the world model imagines (paper Appendix, "pixel decoder").

A transformer decoder: one learned query per image patch cross-attends to the projected tokens; each
query's output is the patch's pixels. It trains as its own stage on a slot cache with the encoder frozen
(``worlddp.train.pixel_decoder_stage``).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn as nn


@dataclass(frozen=True)
class PixelDecoderConfig:
    num_slots: int = 3
    slot_dim: int = 64
    image_size: int = 64
    patch_size: int = 8
    hidden: int = 128
    depth: int = 2
    heads: int = 4

    def __post_init__(self):
        if self.image_size % self.patch_size:
            raise ValueError(f"pixel_decoder.patch_size={self.patch_size} must divide the image size {self.image_size}")


class PixelDecoder(nn.Module):
    """(..., N, d) tokens -> (..., 3, H, W) images in [0, 1]."""

    def __init__(self, cfg: PixelDecoderConfig):
        super().__init__()
        self.cfg = cfg
        grid = cfg.image_size // cfg.patch_size
        self.tokens_in = nn.Linear(cfg.slot_dim, cfg.hidden)
        self.token_position = nn.Parameter(torch.randn(1, cfg.num_slots, cfg.hidden) * 0.02)  # slot n = entity n
        self.queries = nn.Parameter(torch.randn(1, grid * grid, cfg.hidden) * 0.02)
        layer = nn.TransformerDecoderLayer(
            cfg.hidden, cfg.heads, 2 * cfg.hidden, dropout=0.0, batch_first=True, norm_first=True
        )
        self.decoder = nn.TransformerDecoder(layer, cfg.depth)
        self.pixels_out = nn.Linear(cfg.hidden, 3 * cfg.patch_size**2)

    def forward(self, tokens: torch.Tensor) -> torch.Tensor:
        lead, (n, d) = tokens.shape[:-2], tokens.shape[-2:]
        memory = self.tokens_in(tokens.reshape(-1, n, d)) + self.token_position  # (B, N, h)
        patches = self.pixels_out(self.decoder(self.queries.expand(len(memory), -1, -1), memory))  # (B, g*g, 3 p p)
        g, p = self.cfg.image_size // self.cfg.patch_size, self.cfg.patch_size
        images = (
            patches.reshape(-1, g, g, 3, p, p).permute(0, 3, 1, 4, 2, 5).reshape(-1, 3, g * p, g * p)
        )  # (B, 3, H, W)
        return torch.sigmoid(images).reshape(*lead, 3, g * p, g * p)

    @torch.no_grad()
    def images(self, tokens: torch.Tensor) -> torch.Tensor:
        """(..., N, d) -> (..., 3, H, W) uint8, for pictures."""
        device = self.queries.device
        return (self(tokens.to(device)) * 255).round().to(torch.uint8).cpu()


def psnr(mse: float) -> float:
    """Peak signal-to-noise ratio (dB) of a mean squared error on [0, 1] pixels."""
    return float(10 * torch.log10(torch.tensor(1.0 / max(mse, 1e-12))))
