"""Reading sampled windows of play data: the moves between their frames as latent actions and gaps, a
world model's teacher-forced predictions of them, and fixed validation samples of any buffer."""

from __future__ import annotations

import torch
import torch.nn as nn

from worlddp.data import keys as dk
from worlddp.modules.oce import SLOTS

VAL_BATCHES = 4  # fixed validation windows / frames: VAL_BATCHES x batch_size


def window_moves(model: nn.Module, window) -> tuple[torch.Tensor, torch.Tensor]:
    """Latent actions (B, n-1, A) and time gaps (B, n-1) of the moves between a window's frames, from
    ``model.encoder`` (the action encoder of a ``WorldModel`` or a ``LeWorldModel``)."""
    chunks, lengths = window[dk.ACTION_CHUNK][:, :-1], window[dk.CHUNK_LEN][:, :-1]  # (B, K, L, 5), (B, K)
    b, k = lengths.shape
    latents = model.encoder(chunks.reshape(b * k, *chunks.shape[2:]), lengths.reshape(-1)).reshape(b, k, -1)
    steps = window[dk.STEP].squeeze(-1)
    return latents, (steps[:, 1:] - steps[:, :-1]).float()


def fixed_batches(buffer, seed: int, count: int = VAL_BATCHES) -> list:
    """``count`` samples of ``buffer`` drawn with their own seeded generator (the same every call)."""
    buffer.set_rng(torch.Generator().manual_seed(seed))
    return [buffer.sample() for _ in range(count)]


def window_predictions(model: nn.Module, window) -> tuple[torch.Tensor, torch.Tensor]:
    """(predictions of frames 1..n-1 from the frames before, the frames 1..n-1) of a (B, n) window, by a
    ``WorldModel``'s CDiT (one teacher-forced pass)."""
    latents, gaps = window_moves(model, window)
    return model.dynamics(window[SLOTS][:, :-1], latents, gaps), window[SLOTS][:, 1:]
