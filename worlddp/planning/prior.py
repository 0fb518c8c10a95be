"""Where an action encoder's latent actions live: the planners search there.

The action encoder has no bound, so a planner that adds a fixed sigma * N(0, I) to its means can walk
off the set of latents that real action chunks produce, and its subgoals then have no actions behind
them. ``LatentPrior`` holds the latents of real play chunks of ``gap`` steps: their per-dimension mean
and spread (the PF's sigma and CEM's initial std are in units of that spread), the box between their
``QUANTILE`` and ``1 - QUANTILE`` quantiles (the latent env's action spec, onto which every candidate is
projected), and the latents themselves, to say how far a plan lies from any real chunk (and, with
``planner.real_latents``, to replace each candidate latent by the nearest real one: the box alone still
holds latents far from any real chunk, where the world model has never been trained).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from worlddp.modules.dynamics import ActionEncoder

QUANTILE = 0.005
PRIOR_CHUNKS = 4096  # real play chunks encoded for a prior


@dataclass
class LatentPrior:
    """Per-dimension ``mean``, ``std``, ``low``, ``high`` (A,) and the real ``latents`` (K, A)."""

    mean: torch.Tensor
    std: torch.Tensor
    low: torch.Tensor
    high: torch.Tensor
    latents: torch.Tensor

    @classmethod
    def from_chunks(cls, encoder: ActionEncoder, chunks: torch.Tensor) -> LatentPrior:
        """The prior of the latents of real action chunks (K, L, 5) of one length."""
        lengths = torch.full((chunks.shape[0],), chunks.shape[1], dtype=torch.long, device=chunks.device)
        with torch.no_grad():
            latents = encoder(chunks, lengths)  # (K, A)
        quantiles = torch.quantile(latents, torch.tensor([QUANTILE, 1 - QUANTILE], device=latents.device), dim=0)
        return cls(latents.mean(0), latents.std(0).clamp(min=1e-6), quantiles[0], quantiles[1], latents)

    def to(self, device) -> LatentPrior:
        return LatentPrior(*(t.to(device) for t in (self.mean, self.std, self.low, self.high, self.latents)))

    def nearest(self, latents: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(..., A) -> (distance (...), index (...)) of the nearest real latent, per dimension in units of ``std``."""
        flat = (latents.reshape(-1, latents.shape[-1]) - self.mean) / self.std
        real = (self.latents - self.mean) / self.std
        distance, index = torch.cdist(flat, real).min(-1)
        return distance.reshape(latents.shape[:-1]), index.reshape(latents.shape[:-1])

    def nearest_distance(self, latents: torch.Tensor) -> torch.Tensor:
        """(..., A) -> (...): distance to the nearest real latent, per dimension in units of ``std``."""
        return self.nearest(latents)[0]

    def snap(self, latents: torch.Tensor) -> torch.Tensor:
        """(..., A) -> (..., A): each latent replaced by the nearest real one (``planner.real_latents``)."""
        return self.latents[self.nearest(latents)[1]]

    def typical_distance(self) -> float:
        """The median distance of a real latent to its nearest other distinct real latent (the scale of the
        above; chunks drawn twice count once)."""
        real = ((self.latents - self.mean) / self.std).unique(dim=0)
        if len(real) < 2:
            raise ValueError("the prior holds fewer than two distinct latents: collect more play data")
        distances = torch.cdist(real, real)
        distances.fill_diagonal_(float("inf"))
        return float(distances.min(-1).values.median())
