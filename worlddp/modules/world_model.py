"""``WorldModel``: the action encoder and the CDiT trained together, and the inputs the contact head reads
from slots (flattened, or the mean of the frozen OCE decoder's reconstruction)."""

from __future__ import annotations

import torch
import torch.nn as nn

from worlddp.modules.dynamics import ActionEncoder, CDiT


class WorldModel(nn.Module):
    """The action encoder and the CDiT, trained together on windows of cached slots."""

    def __init__(self, encoder: ActionEncoder, dynamics: CDiT):
        super().__init__()
        self.encoder, self.dynamics = encoder, dynamics


def flatten_slots(slots: torch.Tensor) -> torch.Tensor:
    """(B, N, d) -> (B, N d): the contact head's ``slots`` input."""
    return slots.flatten(-2)


class ReconstructionMean(nn.Module):
    """(B, N, d) slots -> (B, D): the mean over patches of the frozen OCE decoder's reconstruction."""

    def __init__(self, decoder: nn.Module):
        super().__init__()
        self.decoder = decoder.requires_grad_(False)

    def forward(self, slots: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            return self.decoder(slots)[1].mean(1)  # (B, P, D) -> (B, D)
