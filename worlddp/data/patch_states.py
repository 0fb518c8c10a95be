"""Patch-state cache: the frozen backbone's patch features, pooled on their grid, as the states of the
patch-level baselines (DINO-WM, and WorldDP "w/o OCE").

It is written in the slot-cache format (``DIR/slots/patches<pool>-<feature cache>/``, ``slots`` (P', D)
float32, ``slots.json`` with ``num_slots`` = P' tokens and ``slot_dim`` = D), so the dynamics, contact
and policy stages train on it unchanged (``slots=patches...``). Its card's source says it holds patches,
which backbone and pooling made them, and from which rendition: ``load_state_encoder`` rebuilds the
same map from camera images at run time.
"""

from __future__ import annotations

from pathlib import Path

from tensordict import TensorDict
from tqdm import tqdm

from worlddp.data.dataset import PlayData
from worlddp.data.features import cache_identity, cache_name, open_features
from worlddp.data.slots import SLOT_CARD, SLOT_DIR
from worlddp.data.storage import DerivedColumns
from worlddp.modules.backbones import FEATURES
from worlddp.modules.oce import SLOTS
from worlddp.modules.state_encoders import pool_patches

PATCHES = "patches"  # the ``kind`` of a patch-state cache's source


def encode_patch_states(
    root: str | Path, rendition: str, backbone, pool: int, weights: str | None = None, progress: bool = True
) -> Path:
    """Write the pooled patch features of every stored frame (from the feature cache of ``rendition`` and
    ``backbone``, loaded from ``weights``); returns the cache dir."""
    root = Path(root)
    data = PlayData(root)
    features = open_features(root, rendition, backbone)
    identity = cache_identity(rendition, backbone)
    source = {"kind": PATCHES, "pool": pool, "weights": weights, **identity}
    grid = int(round(features[FEATURES].shape[1] ** 0.5))
    if grid % pool:
        raise ValueError(
            f"pool={pool} does not divide the {grid} x {grid} patch grid of {rendition}: use a divisor of {grid}"
        )
    num_tokens = (grid // pool) ** 2
    directory = root / SLOT_DIR / f"{PATCHES}{pool}-{cache_name(identity)}"
    length = data.episode_len
    cache = DerivedColumns(
        directory,
        SLOT_CARD,
        source,
        data.card["collection"]["episodes"],
        length,
        num_slots=num_tokens,
        slot_dim=backbone.feature_dim,
    )
    for slot in tqdm(
        cache.pending(len(data.episode_ids)), desc=f"encode {directory.name}", unit="ep", disable=not progress
    ):
        rows = features[FEATURES][slot * length : (slot + 1) * length].float()
        cache.commit(slot, TensorDict({SLOTS: pool_patches(rows, pool)}, batch_size=[length]))
    return directory


def is_patch_cache(slot_card: dict) -> bool:
    """Whether a state cache holds pooled patch features (no object tokens) rather than OCE slots."""
    return slot_card["source"].get("kind") == PATCHES
