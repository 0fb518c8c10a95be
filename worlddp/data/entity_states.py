"""Entity-state cache: one token per entity from the privileged state of every frame, normalised, as the
states of the entity-state track (no rendering, no OCE).

It is written in the slot-cache format (``DIR/slots/entities-<dataset>/``, ``slots`` (E, 9) float32,
``slots.json`` with ``num_slots`` = E and ``slot_dim`` = 9), so the dynamics, contact and policy stages
train on it unchanged (``slots=entities-...``). Its card's source names the dataset it was made from and
holds the normalisation: per column a mean, and one scale per group of columns of an entity (position,
yaw, gripper, velocity; see ``worlddp.envs.entities``), so that distances stay isotropic in space.
``EntityStateEncoder`` applies the same normalisation to an env's ``entity_state`` at run time.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import torch
from tensordict import TensorDict, TensorDictBase
from tqdm import tqdm

from worlddp.data.dataset import PlayData
from worlddp.data.slots import SLOT_CARD, SLOT_DIR, open_slots
from worlddp.data.storage import DatasetMismatch, DerivedColumns, dataset_identity, read_json
from worlddp.envs import get_task, keys
from worlddp.envs.entities import ENTITY_WIDTH, EntityLayout, entity_features
from worlddp.modules.oce import SLOTS
from worlddp.modules.state_encoders import EntityStateEncoder

ENTITIES = "entities"  # the ``kind`` of an entity-state cache's source
COLUMN_GROUPS = {  # columns of each entity kind that share one scale
    "robot": [[0, 1, 2], [3, 4], [5], [6, 7, 8]],
    "cube": [[0, 1, 2], [3, 4]],
    "other": [[0]],  # buttons, drawer, window
}
MIN_SCALE = 1e-6  # columns that never change (the background, the padding) are left unscaled


def _groups(entity: str) -> list[list[int]]:
    if entity == "background":
        return []
    return COLUMN_GROUPS["robot" if entity == "robot" else "cube" if entity.startswith("cube") else "other"]


def frame_features(layout: EntityLayout, frame: TensorDictBase, is_scene: bool) -> torch.Tensor:
    """(..., E, ENTITY_WIDTH) raw entity features of play rows ``frame`` (stored, or a ``PlayEnv``'s)."""
    scene = {}
    if is_scene:
        scene = {
            "button_states": frame[keys.BUTTON_STATES],
            "drawer_pos": frame[keys.DRAWER_POS],
            "window_pos": frame[keys.WINDOW_POS],
        }
    return entity_features(
        layout,
        frame[keys.EE_POS],
        frame[keys.EE_YAW],
        frame[keys.EE_VEL],
        frame[keys.GRIPPER_STATE],
        frame[keys.QPOS],
        **scene,
    )


def stored_features(data: PlayData, layout: EntityLayout, rows: torch.Tensor) -> torch.Tensor:
    """(R, E, ENTITY_WIDTH) raw entity features of stored frames ``rows``."""
    return frame_features(layout, data.storage[rows], get_task(data.task).is_scene)


def normalisation(features: torch.Tensor, entities: tuple[str, ...]) -> tuple[torch.Tensor, torch.Tensor]:
    """(mean, scale), each (E, ENTITY_WIDTH), of features (R, E, ENTITY_WIDTH): the column means, and per
    group of columns the root mean variance (1 where a column never changes)."""
    mean, var = features.mean(0), features.var(0)
    scale = torch.ones_like(mean)
    for e, entity in enumerate(entities):
        for columns in _groups(entity):
            scale[e, columns] = var[e, columns].mean().sqrt()
    return mean, torch.where(scale < MIN_SCALE, torch.ones_like(scale), scale)


def task_layout(task: str) -> EntityLayout:
    """The entity layout of ``task`` (from a compiled, never rendered simulator)."""
    spec = get_task(task)
    simulator = spec.make_simulator(image_size=64, look="fast")  # compiled, never rendered
    try:
        return EntityLayout.of(spec, simulator)
    finally:
        simulator.close()


STATS_ROWS = 200_000  # frames the normalisation is computed from (evenly spaced over the train episodes)


def _borrowed_normalisation(like: Path, task: str, entities: tuple[str, ...]) -> tuple[str, dict]:
    """(name, source) of the entity cache ``like`` (DIR/slots/entities-...) of another dataset, whose
    normalisation a cache of ``task`` borrows."""
    card = read_json(like / SLOT_CARD) if (like / SLOT_CARD).is_file() else None
    if card is None or not is_entity_cache(card):
        raise FileNotFoundError(
            f"like={like} is not an entity-state cache: pass DIR/slots/entities-... of a dataset encoded with "
            "recipes/encode.py states=entities"
        )
    source = card["source"]
    if source["dataset"]["task"] != task or tuple(source["entities"]) != entities:
        raise DatasetMismatch(
            f"like={like} holds {source['dataset']['task']} tokens of {source['entities']}, not {task}'s "
            f"{list(entities)}: pass an entity cache of a {task} dataset"
        )
    return like.name, source


def encode_entity_states(root: str | Path, progress: bool = True, like: str | Path | None = None) -> Path:
    """Write the normalised entity tokens of every stored frame of ``root``; returns the cache dir. The
    dataset must be complete: its normalisation is computed once, from its train episodes.

    ``like``: the entity cache of another dataset (DIR/slots/entities-...) whose normalisation and name
    this cache takes instead, so that a model trained on that cache reads this one the same way (the
    world model's action-replay data)."""
    root = Path(root)
    data = PlayData(root)
    if not data.card["counts"].get("complete"):
        raise ValueError(
            f"{root} is not completely collected ({data.card['counts'].get('episodes')} of "
            f"{data.card['collection']['episodes']} episodes): finish recipes/collect.py first (it resumes)"
        )
    layout = task_layout(data.task)
    length = data.episode_len
    dataset = dataset_identity(data.card)
    if like is None:
        train_rows = (data.slots("train")[:, None] * length + torch.arange(length)).reshape(-1)
        sample = train_rows[torch.linspace(0, len(train_rows) - 1, min(STATS_ROWS, len(train_rows))).long()]
        mean, scale = normalisation(stored_features(data, layout, sample), layout.entities)
        digest = hashlib.sha256(json.dumps(dataset, sort_keys=True).encode()).hexdigest()[:12]
        name, borrowed = f"{ENTITIES}-{digest}", {}
    else:
        name, source = _borrowed_normalisation(Path(like), data.task, layout.entities)
        mean, scale = torch.tensor(source["mean"]), torch.tensor(source["scale"])
        borrowed = {"normalised_like": source["dataset"]}
    identity = {
        "kind": ENTITIES,
        "dataset": dataset,
        "entities": list(layout.entities),
        "mean": mean.tolist(),
        "scale": scale.tolist(),
        **borrowed,
    }
    directory = root / SLOT_DIR / name
    cache = DerivedColumns(
        directory,
        SLOT_CARD,
        identity,
        data.card["collection"]["episodes"],
        length,
        num_slots=len(layout.entities),
        slot_dim=ENTITY_WIDTH,
    )
    encoder = EntityStateEncoder(mean, scale)
    for slot in tqdm(
        cache.pending(len(data.episode_ids)), desc=f"encode {directory.name}", unit="ep", disable=not progress
    ):
        rows = torch.arange(slot * length, (slot + 1) * length)
        cache.commit(slot, TensorDict({SLOTS: encoder(stored_features(data, layout, rows))}, batch_size=[length]))
    return directory


def open_tokens_like(root: str | Path, play: str | Path, name: str, slot_card: dict, made_for: str) -> PlayData:
    """Dataset ``root`` with its entity cache ``name`` joined, which must be encoded with the normalisation of
    cache ``name`` of dataset ``play`` (card ``slot_card``): its own, or borrowed with
    ``encode_entity_states(like=...)``, so that a model trained on ``play`` reads it the same way;
    ``made_for`` names the setting in errors."""
    if not is_entity_cache(slot_card):
        raise ValueError(f"{made_for}={root} is read as entity tokens: the model must be trained on entity states")
    data = PlayData(root)
    made_from = slot_card["source"]["dataset"]
    if data.task != made_from["task"]:
        raise ValueError(
            f"{made_for}={root} holds {data.task} play, not {made_from['task']}: pass a {made_from['task']} dataset"
        )
    card_path = Path(root) / SLOT_DIR / name / SLOT_CARD
    source = read_json(card_path)["source"] if card_path.is_file() else {}
    if made_from not in (source.get("dataset"), source.get("normalised_like")):
        raise DatasetMismatch(
            f"{made_for}={root} has no state cache {name} encoded like {play}'s, which the model trained on: make "
            f"it with `python recipes/encode.py data={root} states=entities like={Path(play) / SLOT_DIR / name}`"
        )
    data.join(open_slots(root, name))
    return data


def is_entity_cache(slot_card: dict) -> bool:
    return slot_card["source"].get("kind") == ENTITIES
