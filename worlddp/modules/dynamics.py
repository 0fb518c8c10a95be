"""World-model dynamics over slots (paper Section 3.2): an action encoder that compresses a variable-length
action chunk into one latent action, and a CDiT-style transformer that predicts the next frame's slots.

The CDiT is a direct next-state regressor (no denoising, as DexWM's code does). Its tokens are the N slots
of a frame. A block has self-attention among the predicted frame's slots, cross-attention from them to
the slots of the context frames (block-causal: the prediction for frame k+1 sees frames <= k), and an
MLP, each gated and modulated by AdaLN-Zero from the latent action and the time gap. All predictions
of a window come out of one pass (teacher forcing); a rollout calls it once per step for the whole
batch of candidates.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn as nn
import torch.nn.functional as F
from tensordict.nn import TensorDictModule

ACTION_DIM = 5


@dataclass(frozen=True)
class ActionEncoderConfig:
    """Paper: 5 -> 256 hidden, depth 3, 4 heads -> 32-d latent action."""

    hidden: int = 256
    depth: int = 3
    heads: int = 4
    latent_dim: int = 32
    max_len: int = 128


class ActionEncoder(nn.Module):
    """(B, L, 5) action chunks with (B,) lengths -> (B, latent_dim) latent actions (CLS readout;
    padded steps are masked out of attention, so padding never changes the latent)."""

    def __init__(self, cfg: ActionEncoderConfig = ActionEncoderConfig()):
        super().__init__()
        self.cfg = cfg
        self.embed = nn.Linear(ACTION_DIM, cfg.hidden)
        self.cls = nn.Parameter(torch.zeros(1, 1, cfg.hidden))
        self.position = nn.Parameter(torch.randn(1, cfg.max_len + 1, cfg.hidden) * 0.02)
        layer = nn.TransformerEncoderLayer(
            cfg.hidden, cfg.heads, 4 * cfg.hidden, dropout=0.0, batch_first=True, norm_first=True
        )
        self.encoder = nn.TransformerEncoder(layer, cfg.depth, enable_nested_tensor=False)
        self.norm = nn.LayerNorm(cfg.hidden)
        self.out = nn.Linear(cfg.hidden, cfg.latent_dim)

    def forward(self, chunk: torch.Tensor, lengths: torch.Tensor) -> torch.Tensor:
        batch, length, _ = chunk.shape
        if length > self.cfg.max_len:
            raise ValueError(f"action chunk of {length} steps is longer than max_len={self.cfg.max_len}")
        x = torch.cat([self.cls.expand(batch, -1, -1), self.embed(chunk)], dim=1) + self.position[:, : length + 1]
        pad = torch.arange(length, device=chunk.device)[None] >= lengths[:, None]  # (B, L): True = padding
        pad = torch.cat([torch.zeros(batch, 1, dtype=torch.bool, device=chunk.device), pad], dim=1)
        return self.out(self.norm(self.encoder(x, src_key_padding_mask=pad)[:, 0]))


@dataclass(frozen=True)
class CDiTConfig:
    """Paper: depth 12, 4 heads, MLP ratio 2; hidden size = slot dim. ``max_context`` frames of history.
    ``hidden``: a width of its own, with linear maps in and out (small tokens: entity states)."""

    num_slots: int = 3
    slot_dim: int = 64
    latent_dim: int = 32
    depth: int = 12
    heads: int = 4
    mlp_ratio: float = 2.0
    max_context: int = 4
    hidden: int | None = None

    @property
    def width(self) -> int:
        return self.hidden or self.slot_dim


def _modulate(x: torch.Tensor, shift: torch.Tensor, scale: torch.Tensor) -> torch.Tensor:
    return x * (1 + scale) + shift


def gap_embedding(gaps: torch.Tensor, dim: int) -> torch.Tensor:
    """(...,) time gaps in steps -> (..., dim) sinusoidal features."""
    half = dim // 2
    freqs = torch.exp(-math.log(1000.0) * torch.arange(half, device=gaps.device) / half)
    angles = gaps.float()[..., None] * freqs
    return torch.cat([angles.sin(), angles.cos()], dim=-1)


class CDiTBlock(nn.Module):
    """AdaLN-Zero block: gated self-attention, cross-attention to the context, MLP (9 modulation chunks)."""

    def __init__(self, dim: int, heads: int, mlp_ratio: float):
        super().__init__()
        self.heads = heads
        self.norm_self = nn.LayerNorm(dim, elementwise_affine=False)
        self.norm_cross = nn.LayerNorm(dim, elementwise_affine=False)
        self.norm_mlp = nn.LayerNorm(dim, elementwise_affine=False)
        self.norm_context = nn.LayerNorm(dim)
        self.self_attn = nn.MultiheadAttention(dim, heads, batch_first=True)
        self.cross_attn = nn.MultiheadAttention(dim, heads, batch_first=True)
        hidden = int(dim * mlp_ratio)
        self.mlp = nn.Sequential(nn.Linear(dim, hidden), nn.GELU(approximate="tanh"), nn.Linear(hidden, dim))
        self.modulation = nn.Sequential(nn.SiLU(), nn.Linear(dim, 9 * dim))
        nn.init.zeros_(self.modulation[1].weight)
        nn.init.zeros_(self.modulation[1].bias)

    def forward(
        self, x: torch.Tensor, context: torch.Tensor, cond: torch.Tensor, cross_mask: torch.Tensor
    ) -> torch.Tensor:
        """x (B, C, N, D) query tokens, context (B, C*N, D), cond (B, C, D), cross_mask (C*N, C*N)."""
        b, c, n, d = x.shape
        chunks = self.modulation(cond)[:, :, None].chunk(9, dim=-1)  # each (B, C, 1, D)
        s_shift, s_scale, s_gate, c_shift, c_scale, c_gate, m_shift, m_scale, m_gate = chunks
        h = _modulate(self.norm_self(x), s_shift, s_scale).reshape(b * c, n, d)
        x = x + s_gate * self.self_attn(h, h, h, need_weights=False)[0].reshape(b, c, n, d)
        h = _modulate(self.norm_cross(x), c_shift, c_scale).reshape(b, c * n, d)
        kv = self.norm_context(context)
        x = x + c_gate * self.cross_attn(h, kv, kv, attn_mask=cross_mask, need_weights=False)[0].reshape(b, c, n, d)
        return x + m_gate * self.mlp(_modulate(self.norm_mlp(x), m_shift, m_scale))


class CDiT(nn.Module):
    """Next-slot predictor. ``forward(frames, latents, gaps)``: frames (B, C, N, d) in time order,
    latents (B, C, A) and gaps (B, C), entry k describing the move from frame k to frame k+1; returns
    (B, C, N, d), entry k the prediction of frame k+1 from frames <= k (one pass, teacher forcing)."""

    def __init__(self, cfg: CDiTConfig):
        super().__init__()
        self.cfg = cfg
        d = cfg.width
        self.embed = nn.Identity() if d == cfg.slot_dim else nn.Linear(cfg.slot_dim, d)
        self.position = nn.Parameter(torch.randn(1, cfg.max_context, cfg.num_slots, d) * 0.02)  # (frame, slot)
        self.cond = nn.Sequential(nn.Linear(cfg.latent_dim + d, d), nn.SiLU(), nn.Linear(d, d))
        self.blocks = nn.ModuleList(CDiTBlock(d, cfg.heads, cfg.mlp_ratio) for _ in range(cfg.depth))
        self.final_norm = nn.LayerNorm(d, elementwise_affine=False)
        self.final_modulation = nn.Sequential(nn.SiLU(), nn.Linear(d, 2 * d))
        self.final = nn.Linear(d, cfg.slot_dim)
        for layer in (self.final_modulation[1], self.final):
            nn.init.zeros_(layer.weight)
            nn.init.zeros_(layer.bias)

    def forward(self, frames: torch.Tensor, latents: torch.Tensor, gaps: torch.Tensor) -> torch.Tensor:
        b, c, n, d = frames.shape
        if c > self.cfg.max_context or (n, d) != (self.cfg.num_slots, self.cfg.slot_dim):
            raise ValueError(
                f"CDiT built for up to {self.cfg.max_context} frames of {self.cfg.num_slots} x {self.cfg.slot_dim} "
                "slots, "
                f"got {c} frames of {n} x {d}"
            )
        width = self.cfg.width
        tokens = self.embed(frames) + self.position[:, :c]  # (B, C, N, width)
        cond = self.cond(torch.cat([latents, gap_embedding(gaps, width)], dim=-1))  # (B, C, width)
        frame_of = torch.arange(c, device=frames.device).repeat_interleave(n)  # token -> frame
        cross_mask = frame_of[None, :] > frame_of[:, None]  # True = blocked: key frame after query frame
        context = tokens.reshape(b, c * n, width)
        x = tokens
        for block in self.blocks:
            x = block(x, context, cond, cross_mask)
        shift, scale = self.final_modulation(cond)[:, :, None].chunk(2, dim=-1)
        return frames + self.final(_modulate(self.final_norm(x), shift, scale))  # residual: zero-init copies

    def rollout(
        self, history: torch.Tensor, latents: torch.Tensor, gaps: torch.Tensor, context: int | None = None
    ) -> torch.Tensor:
        """Autoregressive prediction for a batch of candidates, one forward per step for all of them.

        history (B, H, N, d) known frames; latents (B, T, A) and gaps (B, T) the moves after the last one.
        Returns (B, T, N, d) predicted frames, each from the last ``context`` frames (default: the CDiT's
        whole context; the planners' latent env keeps its own history, usually 1). The latents of the
        known frames do not matter (each prediction depends only on its own latent and earlier frames),
        so zeros stand in for them.
        """
        keep = min(context or self.cfg.max_context, self.cfg.max_context)
        frames = history[:, -keep:]
        predicted = []
        for t in range(latents.shape[1]):
            window_latents = latents.new_zeros(*frames.shape[:2], latents.shape[-1])
            window_latents[:, -1] = latents[:, t]
            window_gaps = gaps.new_zeros(frames.shape[:2])
            window_gaps[:, -1] = gaps[:, t]
            step = self(frames, window_latents, window_gaps)[:, -1:]  # the prediction after the last frame
            predicted.append(step)
            frames = torch.cat([frames, step], dim=1)[:, -keep:]
        return torch.cat(predicted, dim=1)


@dataclass(frozen=True)
class ContactHeadConfig:
    """Paper: two linear layers with SiLU. ``input``: ``slots`` (flattened N x d) or ``reconstruction``
    (mean over patches of the OCE decoder's reconstruction, the paper's "mean of patch features")."""

    input: str = "slots"
    hidden: int = 256
    num_objects: int = 1


class ContactHead(nn.Module):
    """(B, in_dim) -> (B, num_objects) contact logits (inputs: ``worlddp.train.world_model_stage.contact_inputs``)."""

    def __init__(self, cfg: ContactHeadConfig, in_dim: int):
        super().__init__()
        self.cfg = cfg
        self.net = nn.Sequential(nn.Linear(in_dim, cfg.hidden), nn.SiLU(), nn.Linear(cfg.hidden, cfg.num_objects))

    def forward(self, inputs: torch.Tensor) -> torch.Tensor:
        return self.net(inputs)


def contact_loss(logits: torch.Tensor, contact: torch.Tensor) -> torch.Tensor:
    return F.binary_cross_entropy_with_logits(logits, contact.float())


# TensorDict keys of the world-model modules (the OCE's slots are worlddp.modules.oce.SLOTS).
LATENT_ACTION = "latent_action"  # (A,)
CONTEXT_SLOTS = "context_slots"  # (C, N, d) frames in time order
CONTEXT_LATENTS = "context_latents"  # (C, A) the move after each frame
CONTEXT_GAPS = "context_gaps"  # (C,) its length in env steps
PREDICTED_SLOTS = "predicted_slots"  # (C, N, d) entry k predicts frame k + 1
CONTACT_INPUT = "contact_input"  # (in_dim,)
CONTACT_LOGITS = "contact_logits"  # (O,)


def make_action_encoder(cfg: ActionEncoderConfig = ActionEncoderConfig()) -> TensorDictModule:
    """``(action_chunk, chunk_len) -> latent_action`` for a batch of chunks (keys of worlddp.data.keys)."""
    return TensorDictModule(ActionEncoder(cfg), in_keys=["action_chunk", "chunk_len"], out_keys=[LATENT_ACTION])


def make_dynamics(cfg: CDiTConfig) -> TensorDictModule:
    """``(context_slots, context_latents, context_gaps) -> predicted_slots`` (one teacher-forced pass)."""
    return TensorDictModule(
        CDiT(cfg), in_keys=[CONTEXT_SLOTS, CONTEXT_LATENTS, CONTEXT_GAPS], out_keys=[PREDICTED_SLOTS]
    )


def make_contact_head(cfg: ContactHeadConfig, in_dim: int) -> TensorDictModule:
    """``contact_input -> contact_logits``."""
    return TensorDictModule(ContactHead(cfg, in_dim), in_keys=[CONTACT_INPUT], out_keys=[CONTACT_LOGITS])
