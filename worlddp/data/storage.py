"""On-disk play datasets: one directory per dataset, TorchRL ``LazyMemmapStorage`` buffers inside.

::

    DIR/dataset.json                 the card: task, collection config, counts, split, versions, progress
    DIR/states/                      LazyMemmapStorage of the state pass, one frame per row
    DIR/renditions/<S>px-<look>/     LazyMemmapStorage of pixels + entity labels, row-aligned with states
    DIR/renditions/<S>px-<look>/rendition.json

Episodes are fixed-length blocks of rows: slot k holds rows [k L, (k + 1) L). A slot becomes part of the
dataset only when the card that lists it has been replaced atomically *after* its rows were written, so
a process killed at any moment leaves either the old card (the half-written slot is rewritten on the
next run) or the new one (the slot is complete). Nothing already listed is ever written again.
"""

from __future__ import annotations

import json
import os
import platform
from datetime import datetime, timezone
from importlib import metadata
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDictBase
from torchrl.data import LazyMemmapStorage

CARD = "dataset.json"
STATES = "states"
RENDITIONS = "renditions"
RENDITION_CARD = "rendition.json"
FORMAT = "worlddp-play"
VERSION = 1
VAL_EVERY = 10  # episode ids with id % 10 == 9 are validation: 10 %
_VERSIONED = ("worlddp", "torch", "torchrl", "tensordict", "mujoco", "ogbench", "gymnasium", "numpy")


class DatasetMismatch(ValueError):
    """A command was pointed at a dataset made with another task or configuration."""


def is_val_episode(episode_id: int) -> bool:
    return episode_id % VAL_EVERY == VAL_EVERY - 1


def package_versions() -> dict[str, str]:
    versions = {"python": platform.python_version()}
    for name in _VERSIONED:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = "not installed"
    return versions


def write_json_atomic(path: Path, data: dict) -> None:
    """Replace ``path`` by ``data`` in one rename: readers see the old or the new file, never half."""
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w") as file:
        json.dump(data, file, indent=1)
        file.flush()
        os.fsync(file.fileno())
    os.replace(tmp, path)


def read_json(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as error:
        raise ValueError(
            f"{path} is not valid JSON ({error}): worlddp replaces its files atomically, so it was cut short or "
            "edited by "
            "something else; restore it from a copy, or delete the directory it describes and make it again"
        ) from None


def check_same_config(existing: dict[str, Any], requested: dict[str, Any], where: Path) -> None:
    """Raise ``DatasetMismatch`` naming every field where the two configurations differ."""
    fields = sorted(set(existing) | set(requested))
    diffs = [
        f"{k}: {existing.get(k)!r} there, {requested.get(k)!r} asked"
        for k in fields
        if existing.get(k) != requested.get(k)
    ]
    if diffs:
        raise DatasetMismatch(
            f"{where} was made with another configuration ({'; '.join(diffs)}); nothing was written. "
            "Use another out= directory, or the configuration it was made with."
        )


class SlotStore:
    """A ``LazyMemmapStorage`` of ``num_slots`` blocks of ``slot_len`` rows, plus the committed slot list.

    ``committed`` is read from and written to ``card[progress_key]`` by the owner, who writes the card
    atomically after ``write``; this class only keeps the rows and the storage metadata.
    """

    def __init__(self, directory: Path, num_slots: int, slot_len: int, committed_slots: int):
        self.directory = Path(directory)
        self.slot_len = slot_len
        self.storage = LazyMemmapStorage(num_slots * slot_len, scratch_dir=self.directory, existsok=True)
        if committed_slots:
            self.storage.loads(self.directory)  # zero-copy: the memmaps already live in this directory

    def write(self, slot: int, rows: TensorDictBase) -> None:
        if rows.shape != (self.slot_len,):
            raise ValueError(f"slot {slot}: expected {self.slot_len} rows, got {tuple(rows.shape)}")
        self.storage.set(torch.arange(slot * self.slot_len, (slot + 1) * self.slot_len), rows)
        self.storage.dumps(self.directory)  # refreshes the memmaps and the storage metadata in place


def load_card(root: Path) -> dict:
    path = Path(root) / CARD
    if not path.is_file():
        raise FileNotFoundError(
            f"{root} is not a play dataset (no {CARD}); make one with `python recipes/collect.py task=... out={root}`"
        )
    card = read_json(path)
    if card.get("format") != FORMAT:
        raise ValueError(f'{path} is not a worlddp play-dataset card (expected "format": "{FORMAT}")')
    return card


def new_card(task: str, collection: dict[str, Any]) -> dict:
    return {
        "format": FORMAT,
        "version": VERSION,
        "task": task,
        "collection": collection,
        "split": {"val": f"episode id % {VAL_EVERY} == {VAL_EVERY - 1}", "val_fraction": 1 / VAL_EVERY},
        "episode_ids": [],  # slot order: slot k holds episode episode_ids[k]
        "rejected_ids": [],  # scene episodes that left the cube out of view (redone with the next ids)
        "counts": {},
        "renditions": {},
        "versions": package_versions(),
        "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
    }


def dataset_identity(card: dict) -> dict:
    """What names a dataset: its task, its collection settings and when it was created."""
    return {"task": card["task"], "collection": card["collection"], "created": card["created"]}


def update_counts(card: dict) -> None:
    ids = card["episode_ids"]
    val = sum(is_val_episode(i) for i in ids)
    length = card["collection"]["episode_len"]
    card["counts"] = {
        "episodes": len(ids),
        "frames": len(ids) * length,
        "train_episodes": len(ids) - val,
        "val_episodes": val,
        "rejected_episodes": len(card["rejected_ids"]),
        "complete": len(ids) == card["collection"]["episodes"],
    }


class DerivedColumns:
    """Columns derived row by row from the stored states (a rendition, a feature cache, a slot cache),
    in their own directory with a card ``card_name`` recording what they were made from (``identity``)
    and which episode slots are done. Opening one made from something else raises ``DatasetMismatch``;
    ``commit`` writes a slot's rows, then lists it in the atomically replaced card.
    """

    def __init__(self, directory: Path, card_name: str, identity: dict, episodes: int, episode_len: int, **extra):
        self.directory, self.card_path = Path(directory), Path(directory) / card_name
        if self.card_path.exists():
            self.card = read_json(self.card_path)
            check_same_config(self.card["source"], identity, self.directory)
        else:
            self.directory.mkdir(parents=True, exist_ok=True)
            self.card = {"source": identity, "done_slots": [], "versions": package_versions(), **extra}
            write_json_atomic(self.card_path, self.card)
        self.store = SlotStore(self.directory, episodes, episode_len, len(self.card["done_slots"]))

    def pending(self, stored_slots: int) -> list[int]:
        """Slots of the first ``stored_slots`` not derived yet."""
        return sorted(set(range(stored_slots)) - set(self.card["done_slots"]))

    def commit(self, slot: int, rows: TensorDictBase) -> None:
        self.store.write(slot, rows)
        self.card["done_slots"].append(slot)
        write_json_atomic(self.card_path, self.card)
