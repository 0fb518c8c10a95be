"""Frozen patch backbones: (B, 3, H, W) uint8 images -> (B, P, d) patch features.

* ``PixelPatches`` (``backbone=pixels``): raw RGB of each patch plus fixed sinusoidal position
  features. Needs no weights, so everything runs on a fresh machine.
* ``DinoV2`` (``backbone=dinov2``): ViT-S/14 (the paper's), final-normed patch tokens, CLS dropped,
  read from a local checkpoint: the official ``dinov2_vits14_pretrain.pth`` or a folder saved by
  ``transformers`` (``Dinov2Model.save_pretrained``). Nothing is downloaded at run time.
"""

from __future__ import annotations

import hashlib
import math
from pathlib import Path

import torch
import torch.nn as nn
import torch.nn.functional as F
from tensordict.nn import TensorDictModule

from worlddp.envs import keys

FEATURES = "features"  # (P, d) patch features of the frame
DINOV2_URL = "https://dl.fbaipublicfiles.com/dinov2/dinov2_vits14/dinov2_vits14_pretrain.pth"
_IMAGENET_MEAN = (0.485, 0.456, 0.406)
_IMAGENET_STD = (0.229, 0.224, 0.225)


def check_patch_grid(height: int, width: int, patch_size: int, name: str) -> tuple[int, int]:
    if height % patch_size or width % patch_size:
        raise ValueError(
            f"the {name} backbone needs images whose sides are multiples of its patch size {patch_size}, "
            f"got {height}x{width}; render at e.g. {patch_size * max(1, round(height / patch_size))} px"
        )
    return height // patch_size, width // patch_size


def sincos_position_features(grid_h: int, grid_w: int, dim: int) -> torch.Tensor:
    """(grid_h * grid_w, dim) fixed 2-D sine-cosine features, half the channels per axis."""
    if dim % 4:
        raise ValueError(f"position feature size {dim} must be a multiple of 4")
    quarter = dim // 4
    freqs = 1.0 / (10000 ** (torch.arange(quarter) / quarter))
    ys, xs = torch.meshgrid(
        torch.arange(grid_h, dtype=torch.float32), torch.arange(grid_w, dtype=torch.float32), indexing="ij"
    )
    parts = []
    for coord in (ys.reshape(-1), xs.reshape(-1)):
        angles = coord[:, None] * freqs[None]
        parts += [angles.sin(), angles.cos()]
    return torch.cat(parts, dim=1)


class PixelPatches(nn.Module):
    """Raw patch pixels in [0, 1] (3 p^2 values) followed by ``pos_dim`` position features."""

    name = "pixels"

    def __init__(self, patch_size: int = 4, pos_dim: int = 32):
        super().__init__()
        self.patch_size, self.pos_dim = patch_size, pos_dim
        self.feature_dim = 3 * patch_size**2 + pos_dim

    def forward(self, pixels: torch.Tensor) -> torch.Tensor:
        *lead, _, height, width = pixels.shape
        gh, gw = check_patch_grid(height, width, self.patch_size, self.name)
        images = pixels.reshape(-1, 3, height, width).float() / 255.0
        patches = F.unfold(images, self.patch_size, stride=self.patch_size).transpose(1, 2)  # (B, P, 3 p^2)
        pos = sincos_position_features(gh, gw, self.pos_dim).to(patches).expand(patches.shape[0], -1, -1)
        return torch.cat([patches, pos], dim=-1).reshape(*lead, gh * gw, self.feature_dim)


class _Attention(nn.Module):
    def __init__(self, dim: int, heads: int):
        super().__init__()
        self.heads = heads
        self.qkv = nn.Linear(dim, 3 * dim)
        self.proj = nn.Linear(dim, dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, n, d = x.shape
        q, k, v = self.qkv(x).reshape(b, n, 3, self.heads, d // self.heads).permute(2, 0, 3, 1, 4)
        return self.proj(F.scaled_dot_product_attention(q, k, v).transpose(1, 2).reshape(b, n, d))


class _LayerScale(nn.Module):
    def __init__(self, dim: int):
        super().__init__()
        self.gamma = nn.Parameter(torch.full((dim,), 1e-5))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x * self.gamma


class _Mlp(nn.Module):
    def __init__(self, dim: int, hidden: int):
        super().__init__()
        self.fc1, self.fc2 = nn.Linear(dim, hidden), nn.Linear(hidden, dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc2(F.gelu(self.fc1(x)))


class _Block(nn.Module):
    def __init__(self, dim: int, heads: int):
        super().__init__()
        self.norm1, self.attn, self.ls1 = nn.LayerNorm(dim, eps=1e-6), _Attention(dim, heads), _LayerScale(dim)
        self.norm2, self.mlp, self.ls2 = nn.LayerNorm(dim, eps=1e-6), _Mlp(dim, 4 * dim), _LayerScale(dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = x + self.ls1(self.attn(self.norm1(x)))
        return x + self.ls2(self.mlp(self.norm2(x)))


class _PatchEmbed(nn.Module):
    def __init__(self, patch_size: int, dim: int):
        super().__init__()
        self.proj = nn.Conv2d(3, dim, kernel_size=patch_size, stride=patch_size)


class DinoV2(nn.Module):
    """DINOv2 ViT (default ViT-S/14) with the official checkpoint's parameter names.

    Position embeddings are stored for the 518 px pre-training grid (37 x 37) and bicubically resized to
    the input's grid, as DINOv2 does.
    """

    name = "dinov2"

    def __init__(self, dim: int = 384, depth: int = 12, heads: int = 6, patch_size: int = 14, pretrain_grid: int = 37):
        super().__init__()
        self.patch_size, self.feature_dim = patch_size, dim
        self.patch_embed = _PatchEmbed(patch_size, dim)
        self.cls_token = nn.Parameter(torch.zeros(1, 1, dim))
        self.mask_token = nn.Parameter(torch.zeros(1, dim))
        self.pos_embed = nn.Parameter(torch.zeros(1, 1 + pretrain_grid**2, dim))
        self.blocks = nn.ModuleList(_Block(dim, heads) for _ in range(depth))
        self.norm = nn.LayerNorm(dim, eps=1e-6)
        nn.init.trunc_normal_(self.pos_embed, std=0.02)
        nn.init.normal_(self.cls_token, std=1e-6)
        self.register_buffer("mean", torch.tensor(_IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(_IMAGENET_STD).view(1, 3, 1, 1), persistent=False)

    def _positions(self, gh: int, gw: int) -> torch.Tensor:
        cls, grid = self.pos_embed[:, :1], self.pos_embed[:, 1:]
        side = int(math.sqrt(grid.shape[1]))
        if (gh, gw) != (side, side):
            grid = grid.reshape(1, side, side, -1).permute(0, 3, 1, 2)  # (1, d, side, side)
            grid = F.interpolate(grid, size=(gh, gw), mode="bicubic", align_corners=False)
            grid = grid.permute(0, 2, 3, 1).reshape(1, gh * gw, -1)
        return torch.cat([cls, grid], dim=1)

    def forward(self, pixels: torch.Tensor) -> torch.Tensor:
        *lead, _, height, width = pixels.shape
        gh, gw = check_patch_grid(height, width, self.patch_size, self.name)
        images = (pixels.reshape(-1, 3, height, width).float() / 255.0 - self.mean) / self.std
        x = self.patch_embed.proj(images).flatten(2).transpose(1, 2)  # (B, P, d)
        x = torch.cat([self.cls_token.expand(x.shape[0], -1, -1), x], dim=1) + self._positions(gh, gw)
        for block in self.blocks:
            x = block(x)
        return self.norm(x)[:, 1:].reshape(*lead, gh * gw, self.feature_dim)


def _from_transformers(state: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """Rename a ``transformers`` Dinov2Model state dict to the official checkpoint's names."""
    out = {
        "cls_token": state["embeddings.cls_token"],
        "mask_token": state["embeddings.mask_token"].reshape(1, -1),
        "pos_embed": state["embeddings.position_embeddings"],
        "patch_embed.proj.weight": state["embeddings.patch_embeddings.projection.weight"],
        "patch_embed.proj.bias": state["embeddings.patch_embeddings.projection.bias"],
        "norm.weight": state["layernorm.weight"],
        "norm.bias": state["layernorm.bias"],
    }
    depth = 1 + max(int(k.split(".")[2]) for k in state if k.startswith("encoder.layer."))
    for i in range(depth):
        src, dst = f"encoder.layer.{i}.", f"blocks.{i}."
        attn = src + "attention.attention."
        for part in ("weight", "bias"):
            out[dst + f"attn.qkv.{part}"] = torch.cat([state[attn + f"{n}.{part}"] for n in ("query", "key", "value")])
            out[dst + f"attn.proj.{part}"] = state[src + f"attention.output.dense.{part}"]
            for name in ("norm1", "norm2"):
                out[dst + f"{name}.{part}"] = state[src + f"{name}.{part}"]
            for name in ("fc1", "fc2"):
                out[dst + f"mlp.{name}.{part}"] = state[src + f"mlp.{name}.{part}"]
        out[dst + "ls1.gamma"] = state[src + "layer_scale1.lambda1"]
        out[dst + "ls2.gamma"] = state[src + "layer_scale2.lambda1"]
    return out


def read_dinov2_weights(path: str | Path) -> dict[str, torch.Tensor]:
    """A DINOv2 state dict (official names) from the official ``.pth`` or a transformers folder."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(
            f"DINOv2 weights not found at {path}. worlddp never downloads them: fetch the official ViT-S/14 "
            f"checkpoint on a machine with internet ({DINOV2_URL}), or save a transformers model with "
            "`Dinov2Model.from_pretrained('facebook/dinov2-small').save_pretrained(DIR)`, copy it here, and "
            "pass its path as backbone.weights=PATH"
        )
    if path.is_dir():
        safetensors, binary = path / "model.safetensors", path / "pytorch_model.bin"
        if safetensors.exists():
            from safetensors.torch import (
                load_file,  # installed with transformers (the dinov2 extra)
            )

            return _from_transformers(load_file(str(safetensors)))
        if binary.exists():
            return _from_transformers(torch.load(binary, map_location="cpu", weights_only=True))
        raise FileNotFoundError(
            f"{path} holds neither model.safetensors nor pytorch_model.bin of a transformers Dinov2Model"
        )
    state = torch.load(path, map_location="cpu", weights_only=True)
    return _from_transformers(state) if "embeddings.cls_token" in state else state


def weights_checksum(module: nn.Module) -> str:
    """sha256 over the parameters and buffers in name order (identifies a backbone's weights)."""
    digest = hashlib.sha256()
    for name, tensor in sorted(module.state_dict().items()):
        digest.update(name.encode())
        digest.update(tensor.detach().cpu().contiguous().numpy().tobytes())
    return digest.hexdigest()[:16]


def make_backbone(name: str, patch_size: int | None = None, weights: str | None = None) -> TensorDictModule:
    """The frozen backbone ``name`` as a TensorDictModule ``pixels -> features`` in eval mode."""
    if name == "pixels":
        net = PixelPatches(patch_size=patch_size or 4)
    elif name == "dinov2":
        if patch_size not in (None, 14):
            raise ValueError(f"dinov2 ViT-S/14 has patch size 14, not {patch_size}")
        net = DinoV2()
        if weights is None:
            raise ValueError(
                "backbone=dinov2 needs backbone.weights=PATH (the official dinov2_vits14_pretrain.pth or a saved "
                f"transformers folder; download it elsewhere from {DINOV2_URL}); use backbone=pixels to run without"
            )
        net.load_state_dict(read_dinov2_weights(weights))
    else:
        raise ValueError(f"unknown backbone {name!r}; known: pixels, dinov2")
    net.eval().requires_grad_(False)
    module = TensorDictModule(net, in_keys=[keys.PIXELS], out_keys=[FEATURES])
    module.backbone_name, module.feature_dim, module.patch_size = name, net.feature_dim, net.patch_size
    module.checksum = weights_checksum(net)
    return module
