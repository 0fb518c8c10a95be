"""Goal-conditioned diffusion policy (paper Section 3.4): a transformer denoiser over an H-step action
chunk, conditioned on the diffusion step and on one context vector [flat current slots, flat goal slots,
ee_pos, ee_vel], in the layout of Chi et al.'s transformer diffusion policy (time and context as two
memory tokens, causal self-attention over the action tokens). Trained by DDPM with epsilon prediction
on a squared-cosine schedule; sampled by deterministic DDIM in a few steps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn as nn
import torch.nn.functional as F

from worlddp.modules.dynamics import ACTION_DIM

PROPRIO_DIM = 6  # ee_pos (3) + ee_vel (3)


@dataclass(frozen=True)
class DiffusionPolicyConfig:
    """Paper: horizon 40 (DP100: 100), depth 8, 4 heads, hidden 256; 100 DDPM steps."""

    num_slots: int = 3
    slot_dim: int = 64
    horizon: int = 40
    hidden: int = 256
    depth: int = 8
    heads: int = 4
    dropout: float = 0.3  # attention dropout, as Chi et al.'s transformer configs
    train_steps: int = 100
    inference_steps: int = 10
    sample_dim: int = ACTION_DIM  # size of one generated token: an action (5), or a slot (HECRL*'s subgoals)
    causal: bool = True  # causal self-attention over the generated tokens (time-ordered actions)

    @property
    def context_dim(self) -> int:
        return 2 * self.num_slots * self.slot_dim + PROPRIO_DIM


def squared_cosine_alphas_cumprod(steps: int, max_beta: float = 0.999) -> torch.Tensor:
    """Cumulative products of (1 - beta_t) of the squared-cosine schedule (Nichol & Dhariwal), (steps,)."""
    f = lambda t: math.cos((t + 0.008) / 1.008 * math.pi / 2) ** 2  # noqa: E731
    betas = torch.tensor(
        [min(1 - f((i + 1) / steps) / f(i / steps), max_beta) for i in range(steps)], dtype=torch.float64
    )
    return torch.cumprod(1 - betas, 0).float()


class NoiseSchedule(nn.Module):
    """DDPM forward noising and the deterministic DDIM update on one schedule."""

    def __init__(self, steps: int = 100):
        super().__init__()
        self.steps = steps
        self.register_buffer("alphas_cumprod", squared_cosine_alphas_cumprod(steps))

    def add_noise(self, clean: torch.Tensor, noise: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        """x_t = sqrt(a_t) x_0 + sqrt(1 - a_t) eps, for (B, ...) samples at (B,) steps."""
        a = self.alphas_cumprod[t].reshape(-1, *[1] * (clean.dim() - 1))
        return a.sqrt() * clean + (1 - a).sqrt() * noise

    def timesteps(self, count: int) -> list[int]:
        """``count`` DDIM steps spread evenly from the noisiest step down to 0 (1 step: the noisiest)."""
        if not 1 <= count <= self.steps:
            raise ValueError(f"inference steps={count} must be in 1..{self.steps} (the training steps)")
        return torch.linspace(self.steps - 1, 0, count).round().long().tolist()

    def ddim_step(self, x: torch.Tensor, eps: torch.Tensor, t: int, t_prev: int | None) -> torch.Tensor:
        """x_t -> x_{t_prev} (``None``: the clean sample) from predicted noise, with x_0 clipped to [-1, 1]."""
        a = self.alphas_cumprod[t]
        a_prev = self.alphas_cumprod[t_prev] if t_prev is not None else torch.ones_like(a)
        clean = ((x - (1 - a).sqrt() * eps) / a.sqrt()).clamp(-1, 1)
        return a_prev.sqrt() * clean + (1 - a_prev).sqrt() * eps


def step_embedding(t: torch.Tensor, dim: int) -> torch.Tensor:
    """(B,) diffusion steps -> (B, dim) sinusoidal features."""
    half = dim // 2
    freqs = torch.exp(-math.log(10000.0) * torch.arange(half, device=t.device) / (half - 1))
    angles = t.float()[:, None] * freqs
    return torch.cat([angles.sin(), angles.cos()], dim=-1)


class ChunkDenoiser(nn.Module):
    """eps-prediction network: noisy chunk (B, H, s), steps (B,), context (B, C) -> noise (B, H, s), with
    s = ``cfg.sample_dim`` (5 for action chunks)."""

    def __init__(self, cfg: DiffusionPolicyConfig):
        super().__init__()
        self.cfg = cfg
        h = cfg.hidden
        self.action_in = nn.Linear(cfg.sample_dim, h)
        self.action_position = nn.Parameter(torch.zeros(1, cfg.horizon, h))
        self.context_in = nn.Linear(cfg.context_dim, h)
        self.memory_position = nn.Parameter(torch.zeros(1, 2, h))  # [step token, context token]
        self.memory_mlp = nn.Sequential(nn.Linear(h, 4 * h), nn.Mish(), nn.Linear(4 * h, h))
        layer = nn.TransformerDecoderLayer(
            h, cfg.heads, 4 * h, dropout=cfg.dropout, activation="gelu", batch_first=True, norm_first=True
        )
        self.decoder = nn.TransformerDecoder(layer, cfg.depth)
        self.norm = nn.LayerNorm(h)
        self.out = nn.Linear(h, cfg.sample_dim)
        causal = torch.triu(torch.ones(cfg.horizon, cfg.horizon, dtype=torch.bool), diagonal=1)  # True = blocked
        self.register_buffer("causal_mask", causal if cfg.causal else torch.zeros_like(causal), persistent=False)
        nn.init.normal_(self.action_position, std=0.02)
        nn.init.normal_(self.memory_position, std=0.02)

    def forward(self, noisy: torch.Tensor, t: torch.Tensor, context: torch.Tensor) -> torch.Tensor:
        memory = torch.stack([step_embedding(t, self.cfg.hidden), self.context_in(context)], dim=1)  # (B, 2, h)
        memory = self.memory_mlp(memory + self.memory_position)
        x = self.action_in(noisy) + self.action_position[:, : noisy.shape[1]]
        mask = self.causal_mask[: x.shape[1], : x.shape[1]]
        x = self.decoder(
            x, memory, tgt_mask=mask, tgt_is_causal=self.cfg.causal
        )  # stated: torch would test the mask on the host
        return self.out(self.norm(x))


class Normalizer(nn.Module):
    """Training-set statistics: samples (actions) to [-1, 1] by their per-dimension range, the context to
    zero mean and unit variance. Buffers, so they travel in the checkpoint."""

    def __init__(self, context_dim: int, sample_dim: int = ACTION_DIM):
        super().__init__()
        self.sample_dim = sample_dim
        self.register_buffer("action_low", -torch.ones(sample_dim))
        self.register_buffer("action_high", torch.ones(sample_dim))
        self.register_buffer("context_mean", torch.zeros(context_dim))
        self.register_buffer("context_std", torch.ones(context_dim))

    def fit(self, actions: torch.Tensor, contexts: torch.Tensor) -> Normalizer:
        """From (..., s) samples and (..., C) contexts of the training set."""
        actions, contexts = actions.reshape(-1, self.sample_dim), contexts.reshape(-1, contexts.shape[-1])
        low, high = actions.amin(0), actions.amax(0)
        wide = (high - low) > 1e-6  # a constant dimension keeps the default [-1, 1] range
        self.action_low.copy_(torch.where(wide, low, self.action_low))
        self.action_high.copy_(torch.where(wide, high, self.action_high))
        self.context_mean.copy_(contexts.mean(0))
        self.context_std.copy_(contexts.std(0).clamp(min=1e-4))
        return self

    def actions(self, raw: torch.Tensor) -> torch.Tensor:
        return 2 * (raw - self.action_low) / (self.action_high - self.action_low) - 1

    def unactions(self, normalised: torch.Tensor) -> torch.Tensor:
        return (normalised + 1) / 2 * (self.action_high - self.action_low) + self.action_low

    def context(self, raw: torch.Tensor) -> torch.Tensor:
        return (raw - self.context_mean) / self.context_std


def policy_context(
    slots: torch.Tensor, goal_slots: torch.Tensor, ee_pos: torch.Tensor, ee_vel: torch.Tensor
) -> torch.Tensor:
    """(B, N, d), (B, N, d), (B, 3), (B, 3) -> (B, 2 N d + 6): the policy's conditioning vector."""
    return torch.cat([slots.flatten(-2), goal_slots.flatten(-2), ee_pos, ee_vel], dim=-1)


class DiffusionPolicy(nn.Module):
    """The denoiser, its EMA copy (used for sampling in eval mode), the schedule and the normaliser.

    ``loss(context, chunk)`` is the DDPM epsilon-MSE on raw (B, C) contexts and (B, H, s) chunks;
    ``sample(context)`` returns raw (B, H, s) chunks by DDIM (s = 5: actions; HECRL*'s subgoal
    generator is the same model over the N slots of a frame, s = d).
    """

    def __init__(self, cfg: DiffusionPolicyConfig, ema_decay: float = 0.9999, ema_power: float = 0.75):
        super().__init__()
        self.cfg, self.ema_decay, self.ema_power = cfg, ema_decay, ema_power
        self.net = ChunkDenoiser(cfg)
        self.ema = ChunkDenoiser(cfg).requires_grad_(False)
        self.ema.load_state_dict(self.net.state_dict())
        self.schedule = NoiseSchedule(cfg.train_steps)
        self.normalizer = Normalizer(cfg.context_dim, cfg.sample_dim)
        self.register_buffer("ema_updates", torch.zeros((), dtype=torch.long))

    def loss(self, context: torch.Tensor, chunk: torch.Tensor) -> torch.Tensor:
        clean = self.normalizer.actions(chunk)
        noise = torch.randn_like(clean)
        t = torch.randint(0, self.schedule.steps, (clean.shape[0],), device=clean.device)
        predicted = self.net(self.schedule.add_noise(clean, noise, t), t, self.normalizer.context(context))
        return F.mse_loss(predicted, noise)

    @torch.no_grad()
    def update_ema(self) -> None:
        """One EMA step with the warm-up decay of Chi et al.: min(max, 1 - (1 + n)^-power)."""
        self.ema_updates += 1
        decay = min(self.ema_decay, 1 - (1 + self.ema_updates.item()) ** -self.ema_power)
        for ema, live in zip(self.ema.parameters(), self.net.parameters()):
            ema.lerp_(live, 1 - decay)

    def compile_denoiser(self, enabled: bool = True) -> DiffusionPolicy:
        """Sample through ``torch.compile`` of the denoiser (compiled at the first sampling, in the process
        that samples, so the policy still pickles to collector workers)."""
        self._compile, self._compiled = enabled, {}
        return self

    def __getstate__(self):
        return {**self.__dict__, "_compiled": {}}

    def _denoiser(self) -> nn.Module:
        net = self.net if self.training else self.ema
        if not getattr(self, "_compile", False):
            return net
        key = "net" if self.training else "ema"
        if key not in self._compiled:
            self._compiled[key] = torch.compile(net, dynamic=False)
        return self._compiled[key]

    @torch.no_grad()
    def sample(
        self, context: torch.Tensor, steps: int | None = None, generator: torch.Generator | None = None
    ) -> torch.Tensor:
        net = self._denoiser()
        cond = self.normalizer.context(context)
        noise_device = (
            generator.device if generator is not None else context.device
        )  # a CPU generator may drive GPU sampling
        x = torch.randn(
            context.shape[0], self.cfg.horizon, self.cfg.sample_dim, generator=generator, device=noise_device
        ).to(context.device)
        times = self.schedule.timesteps(steps or self.cfg.inference_steps)
        for i, t in enumerate(times):
            eps = net(x, torch.full((x.shape[0],), t, device=x.device), cond)
            x = self.schedule.ddim_step(x, eps, t, times[i + 1] if i + 1 < len(times) else None)
        return self.normalizer.unactions(x)
