"""Feature cache: the frozen backbone's patch features of every frame of a rendition, computed once.

``DIR/features/<rendition>-<backbone>-<checksum>/`` holds a LazyMemmapStorage of ``features`` (P, d)
float16, row-aligned with the states, and ``features.json`` naming the rendition, the backbone and its
weights checksum. Consumers open it through ``open_features``, which refuses a cache made from another
rendition or backbone.
"""

from __future__ import annotations

from pathlib import Path

import torch
from tensordict import TensorDict, TensorDictBase
from tqdm import tqdm

from worlddp.data.dataset import PlayData
from worlddp.data.storage import (
    CARD,
    DerivedColumns,
    check_same_config,
    load_card,
    read_json,
    write_json_atomic,
)
from worlddp.envs import keys
from worlddp.modules.backbones import FEATURES

FEATURE_DIR = "features"
FEATURE_CARD = "features.json"


class FeatureCacheMismatch(ValueError):
    """A feature cache made from another rendition or backbone than the one asked for."""


def cache_identity(rendition: str, backbone) -> dict:
    return {
        "rendition": rendition,
        "backbone": backbone.backbone_name,
        "patch_size": backbone.patch_size,
        "feature_dim": backbone.feature_dim,
        "checksum": backbone.checksum,
    }


def cache_name(identity: dict) -> str:
    return f"{identity['rendition']}-{identity['backbone']}{identity['patch_size']}-{identity['checksum']}"


def cache_features(
    root: str | Path, rendition: str, backbone, batch_size: int = 200, progress: bool = True, device: str = "cpu"
) -> Path:
    """Compute (or finish computing) the features of every stored frame, the backbone on ``device``;
    returns the cache directory."""
    root = Path(root)
    data = PlayData(root, rendition=rendition)
    identity = cache_identity(rendition, backbone)
    directory = root / FEATURE_DIR / cache_name(identity)
    length = data.episode_len
    cache = DerivedColumns(directory, FEATURE_CARD, identity, data.card["collection"]["episodes"], length)
    module = backbone.module.to(device)
    for slot in tqdm(
        cache.pending(len(data.episode_ids)), desc=f"features {directory.name}", unit="ep", disable=not progress
    ):
        pixels = data.rendition[keys.PIXELS][slot * length : (slot + 1) * length]
        with torch.no_grad():
            out = torch.cat([module(pixels[i : i + batch_size].to(device)).cpu() for i in range(0, length, batch_size)])
        cache.commit(slot, TensorDict({FEATURES: out.half()}, batch_size=[length]))
    card = load_card(root)
    card.setdefault("features", {})[cache_name(identity)] = {**identity, "episodes": len(cache.card["done_slots"])}
    write_json_atomic(root / CARD, card)
    return directory


def open_features(root: str | Path, rendition: str, backbone) -> TensorDictBase:
    """The memory-mapped feature cache of (rendition, backbone) over every stored frame, or an error."""
    root = Path(root)
    identity = cache_identity(rendition, backbone)
    directory = root / FEATURE_DIR / cache_name(identity)
    available = sorted(p.name for p in (root / FEATURE_DIR).glob("*")) if (root / FEATURE_DIR).exists() else []
    if not (directory / FEATURE_CARD).exists():
        raise FeatureCacheMismatch(
            f"{root} has no feature cache for rendition {rendition} and backbone {identity['backbone']} "
            f"(patch {identity['patch_size']}, weights {identity['checksum']}); caches there: {available or 'none'}. "
            f"Make it with `python recipes/cache_features.py data={root} rendition={rendition} backbone=...`"
        )
    fcard = read_json(directory / FEATURE_CARD)
    check_same_config(fcard["source"], identity, directory)
    stored = len(load_card(root)["episode_ids"])
    if len(fcard["done_slots"]) < stored:
        raise FeatureCacheMismatch(
            f"the feature cache {directory} covers {len(fcard['done_slots'])} of {stored} episodes; "
            "run recipes/cache_features.py again to finish it"
        )
    return TensorDict.load_memmap(directory)
