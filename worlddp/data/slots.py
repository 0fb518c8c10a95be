"""Slot cache: the trained OCE's slots of every frame, so later stages train on (N, d) states.

``DIR/slots/<run name>-<checkpoint checksum>/`` holds a LazyMemmapStorage of ``slots`` (N, d) float32,
row-aligned with the states, and ``slots.json`` naming the OCE run, its checkpoint checksum, the
rendition and the feature cache it read.
"""

from __future__ import annotations

from pathlib import Path

import torch
from tensordict import TensorDict, TensorDictBase
from tqdm import tqdm

from worlddp.data.dataset import PlayData
from worlddp.data.features import cache_identity, cache_name, open_features
from worlddp.data.storage import (
    DatasetMismatch,
    DerivedColumns,
    dataset_identity,
    load_card,
    read_json,
)
from worlddp.modules.backbones import FEATURES
from worlddp.modules.oce import SLOTS

SLOT_DIR = "slots"
SLOT_CARD = "slots.json"


def encode_slots(
    root: str | Path, run: str | Path, trained: tuple, batch_size: int = 256, progress: bool = True, device: str = "cpu"
) -> Path:
    """Write the slots of every stored frame of ``root`` with the OCE of ``run`` (on ``device``), ``trained``
    = ``worlddp.runs.loaders.load_oce_run(run)``; returns the cache dir."""
    root, run = Path(root), Path(run)
    cfg, model, backbone, checksum = trained
    model.to(device)
    data = PlayData(root, rendition=cfg.rendition)
    features = open_features(root, data.rendition_name, backbone)
    identity = {
        "run": str(run.resolve()),
        "checkpoint": checksum,
        "features": cache_name(cache_identity(data.rendition_name, backbone)),
    }
    directory = root / SLOT_DIR / f"{run.name}-{checksum}"
    length = data.episode_len
    cache = DerivedColumns(
        directory,
        SLOT_CARD,
        identity,
        data.card["collection"]["episodes"],
        length,
        num_slots=model.cfg.num_slots,
        slot_dim=model.cfg.slot_dim,
    )
    for slot in tqdm(
        cache.pending(len(data.episode_ids)), desc=f"encode {directory.name}", unit="ep", disable=not progress
    ):
        rows = features[FEATURES][slot * length : (slot + 1) * length]
        with torch.no_grad():
            out = torch.cat([model(rows[i : i + batch_size].to(device))[0].cpu() for i in range(0, length, batch_size)])
        cache.commit(slot, TensorDict({SLOTS: out}, batch_size=[length]))
    return directory


def run_slot_card(cfg) -> dict:
    """The card of the state cache a training run read (``cfg.data`` / slots / ``cfg.slots``)."""
    card = read_json(Path(cfg.data) / SLOT_DIR / cfg.slots / SLOT_CARD)
    check_cache_dataset(cfg.data, cfg.slots, card)
    return card


def check_cache_dataset(root: str | Path, name: str, card: dict) -> None:
    """Refuse a state cache whose card names another dataset than ``root`` (a cache copied or moved)."""
    made_from = card["source"].get("dataset")
    if made_from is not None and made_from != dataset_identity(load_card(root)):
        raise DatasetMismatch(
            f"state cache {name} in {root} was made from another dataset ({made_from['task']}, created "
            f"{made_from['created']}), "
            f"not from {root}: delete {Path(root) / SLOT_DIR / name} and make it again with recipes/encode.py "
            f"data={root}"
        )


def open_slots(root: str | Path, name: str) -> TensorDictBase:
    """The memory-mapped slot cache ``name`` of ``root`` (complete), or an error saying how to make it."""
    directory = Path(root) / SLOT_DIR / name
    if not (directory / SLOT_CARD).exists():
        raise FileNotFoundError(
            f"{root} has no slot cache {name!r}; make one with `python recipes/encode.py data={root} run=RUN`"
        )
    check_cache_dataset(root, name, read_json(directory / SLOT_CARD))
    return TensorDict.load_memmap(directory)
