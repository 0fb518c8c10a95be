"""Particle-filter seeds: where the search starts.

``PlaySeeds`` (the default): sequences of T consecutive real play chunks of ``gap`` steps, drawn from the
play data and encoded by the action encoder, so the first iteration ranks plans made of real oracle
motion, which the diffusion policy (trained to imitate that oracle) can follow; at random (``play``), or
those that started nearest the current state (``nearby``).

``KeypointSeeds`` (paper Section 3.3): straight end-effector paths to keypoints that cover the
workspace, with yaw and gripper commands, encoded into latent action sequences.

For each of M keypoints (a Latin-hypercube sample of the workspace box, so every axis is covered
evenly) the path from the end effector is split into T equal legs; leg t becomes a chunk of ``gap``
raw actions, each moving 1/gap of the leg (OGBench's actions are position deltas of at most 5 cm per
step), and the action encoder turns it into the latent action of step t. The yaw-rate and gripper
columns of a leg are those of a real play chunk of ``gap`` steps drawn at random (``reference``), so
they stay inside the play data's range; without reference chunks, one random yaw rate and gripper
command per leg.
"""

from __future__ import annotations

import torch
import torch.nn as nn

from worlddp.envs.simulator import TRANSLATION_PER_UNIT
from worlddp.modules.dynamics import ActionEncoder

# OGBench manipspace: the end effector is clipped to this box (metres; ogbench/manipspace/envs/manipspace_env.py).
WORKSPACE = ((0.25, -0.35, 0.02), (0.6, 0.35, 0.35))


def latin_hypercube(n: int, low: torch.Tensor, high: torch.Tensor, batch: tuple[int, ...] = ()) -> torch.Tensor:
    """n points (*batch, n, D) in the box, one in each of the n strata of every axis."""
    d = low.shape[-1]
    strata = (
        torch.argsort(torch.rand(*batch, d, n, device=low.device), dim=-1).transpose(-1, -2).float()
    )  # (*batch, n, D)
    return low + (strata + torch.rand(*batch, n, d, device=low.device)) / n * (high - low)


class KeypointSeeds(nn.Module):
    """``forward(ee_pos (*B, 3)) -> (*B, num_seeds, horizon, latent_dim)`` initial particle means."""

    def __init__(
        self,
        action_encoder: ActionEncoder,
        num_seeds: int,
        horizon: int,
        gap: int,
        workspace=WORKSPACE,
        reference: torch.Tensor | None = None,
    ):
        super().__init__()
        if gap > action_encoder.cfg.max_len:
            raise ValueError(
                f"gap={gap} env steps per latent action exceeds the action encoder's "
                f"max_len={action_encoder.cfg.max_len}"
            )
        if reference is not None and reference.shape[-2:] != (gap, 5):
            raise ValueError(f"reference chunks of shape {tuple(reference.shape)} must be (K, gap={gap}, 5)")
        self.encoder, self.num_seeds, self.horizon, self.gap = action_encoder, num_seeds, horizon, gap
        self.register_buffer("low", torch.tensor(workspace[0]))
        self.register_buffer("high", torch.tensor(workspace[1]))
        self.register_buffer(
            "reference", None if reference is None else reference[..., 3:].clone()
        )  # (K, gap, 2): yaw, gripper

    def raw_chunks(self, ee_pos: torch.Tensor, states: torch.Tensor | None = None) -> torch.Tensor:
        """The raw action chunks (*B, M, T, gap, 5) of the seed paths (``states`` is not read: the keypoints
        depend on the end effector only; one call for every kind of seeds)."""
        batch, m, t = ee_pos.shape[:-1], self.num_seeds, self.horizon
        keypoints = latin_hypercube(m, self.low, self.high, batch)  # (*B, M, 3)
        leg = (keypoints - ee_pos.unsqueeze(-2)) / t  # (*B, M, 3): every leg of a path is the same
        move = (leg / (self.gap * TRANSLATION_PER_UNIT)).clamp(-1, 1)  # per-step action units
        move = move[..., None, None, :].expand(*batch, m, t, self.gap, 3)
        dev = ee_pos.device
        if self.reference is not None:
            drawn = torch.randint(len(self.reference), (*batch, m, t), device=dev)
            return torch.cat([move, self.reference[drawn]], dim=-1)  # yaw and gripper of real chunks
        yaw = (2 * torch.rand(*batch, m, t, 1, 1, device=dev) - 1).expand(*batch, m, t, self.gap, 1)
        grip = torch.where(torch.rand(*batch, m, t, 1, 1, device=dev) < 0.5, -1.0, 1.0).expand(
            *batch, m, t, self.gap, 1
        )
        return torch.cat([move, yaw, grip], dim=-1)

    def forward(self, ee_pos: torch.Tensor, states: torch.Tensor | None = None) -> torch.Tensor:
        chunks = self.raw_chunks(ee_pos)
        flat = chunks.reshape(-1, self.gap, chunks.shape[-1])  # (B*M*T, gap, 5)
        lengths = torch.full((flat.shape[0],), self.gap, dtype=torch.long, device=flat.device)
        with torch.no_grad():
            latents = self.encoder(flat, lengths)
        return latents.reshape(*chunks.shape[:-2], -1)


class PlaySeeds(nn.Module):
    """``forward(ee_pos (*B, 3), states (*B, N, d) = None) -> (*B, num_seeds, T, latent_dim)``: ``num_seeds``
    sequences from a library of real play sequences (K, T, gap, 5) and their latents; ``raw_chunks`` gives
    the raw actions of the same draw (the planners over raw chunks).

    Drawn at random, or, given ``starts`` (K, N, d), the states the sequences started from (``seeds=nearby``),
    the ``num_seeds`` sequences that started nearest the current ``states`` (squared distance over every
    token): motion that play made from a situation like this one, which the world model has seen.
    """

    def __init__(
        self,
        action_encoder: ActionEncoder,
        sequences: torch.Tensor,
        num_seeds: int,
        starts: torch.Tensor | None = None,
    ):
        super().__init__()
        k, t, gap, _ = sequences.shape
        if gap > action_encoder.cfg.max_len:
            raise ValueError(
                f"gap={gap} env steps per latent action exceeds the action encoder's "
                f"max_len={action_encoder.cfg.max_len}"
            )
        if starts is not None and (len(starts) != k or num_seeds > k):
            raise ValueError(
                f"nearby play seeds: {len(starts)} start states for {k} sequences, {num_seeds} seeds drawn; "
                "give one start per sequence and at most as many seeds as sequences"
            )
        self.num_seeds, self.horizon, self.gap = num_seeds, t, gap
        flat = sequences.reshape(k * t, gap, sequences.shape[-1])  # (K T, gap, 5)
        lengths = torch.full((flat.shape[0],), gap, dtype=torch.long, device=flat.device)
        with torch.no_grad():
            latents = action_encoder(flat, lengths).reshape(k, t, -1)
        self.register_buffer("sequences", sequences.clone())
        self.register_buffer("latents", latents)
        self.register_buffer("starts", None if starts is None else starts.float().clone())

    def _draw(self, ee_pos: torch.Tensor, states: torch.Tensor | None) -> torch.Tensor:
        batch = ee_pos.shape[:-1]
        if self.starts is None:
            return torch.randint(len(self.latents), (*batch, self.num_seeds), device=ee_pos.device)
        if states is None:
            raise ValueError("nearby play seeds are drawn near the current states: call seeds(ee_pos, states)")
        current = states.reshape(-1, 1, *self.starts.shape[1:])  # (B, 1, N, d)
        distance = (self.starts - current).pow(2).flatten(2).sum(-1)  # (B, K)
        return distance.topk(self.num_seeds, largest=False).indices.reshape(*batch, self.num_seeds)

    def raw_chunks(self, ee_pos: torch.Tensor, states: torch.Tensor | None = None) -> torch.Tensor:
        """The raw action chunks (*B, M, T, gap, 5) of a draw."""
        return self.sequences[self._draw(ee_pos, states)]

    def forward(self, ee_pos: torch.Tensor, states: torch.Tensor | None = None) -> torch.Tensor:
        return self.latents[self._draw(ee_pos, states)]
