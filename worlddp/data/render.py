"""The render pass: replay stored states (rendering is deterministic) into a rendition of pixels and
entity-label maps, episode by episode, in parallel worker processes, resumably.

A rendition is named by its size and look (``64px-fast``, ``224px-faithful``); another size or look
is a new directory beside the others, and an existing one is only ever completed, never rewritten.
"""

from __future__ import annotations

import multiprocessing as mp
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict
from tqdm import tqdm

from worlddp.data import keys as dk
from worlddp.data.storage import (
    CARD,
    RENDITION_CARD,
    RENDITIONS,
    STATES,
    DerivedColumns,
    load_card,
    write_json_atomic,
)
from worlddp.envs import keys
from worlddp.envs.simulator import LOOKS, Simulator, check_image_size
from worlddp.envs.state import SimState
from worlddp.envs.tasks import get_task

_worker_sim: Simulator | None = None


def rendition_name(image_size: int, look: str) -> str:
    return f"{image_size}px-{look}"


def _start_worker(task: str, image_size: int, look: str) -> None:
    global _worker_sim
    torch.set_num_threads(1)
    _worker_sim = get_task(task).make_simulator(image_size, look)


def _render_episode(job: tuple[int, np.ndarray, np.ndarray, np.ndarray | None]):
    """(slot, qpos (L, nq), qvel (L, nv), buttons (L, 2) or None) -> (slot, pixels, labels)."""
    slot, qpos, qvel, buttons = job
    sim = _worker_sim
    pixels = np.empty((len(qpos), 3, sim.image_size, sim.image_size), dtype=np.uint8)
    labels = np.empty((len(qpos), sim.image_size, sim.image_size), dtype=np.uint8)
    for t in range(len(qpos)):
        sim.set_state(
            SimState(qpos[t].astype(np.float64), qvel[t].astype(np.float64), None if buttons is None else buttons[t])
        )
        pixels[t] = sim.render().transpose(2, 0, 1)
        labels[t] = sim.render_labels()
    return slot, pixels, labels


def render(
    root: str | Path, image_size: int = 224, look: str = "faithful", workers: int = 1, progress: bool = True
) -> dict:
    """Render every stored episode of the dataset at ``root`` not yet in the rendition; returns its card."""
    root = Path(root)
    card = load_card(root)
    image_size = check_image_size(image_size)
    if look not in LOOKS:
        raise ValueError(f"look={look!r} is not one of {LOOKS}")
    if workers < 1:
        raise ValueError(f"workers={workers} must be at least 1")
    name = rendition_name(image_size, look)
    directory = root / RENDITIONS / name
    identity = {
        "task": card["task"],
        "collection": card["collection"],
        "created": card["created"],
        "image_size": image_size,
        "look": look,
    }
    length = card["collection"]["episode_len"]
    rendition = DerivedColumns(directory, RENDITION_CARD, identity, card["collection"]["episodes"], length)
    stored = len(card["episode_ids"])
    pending = rendition.pending(stored)
    states = TensorDict.load_memmap(root / STATES)
    is_scene = get_task(card["task"]).is_scene

    def jobs():
        for slot in pending:
            rows = slice(slot * length, (slot + 1) * length)
            buttons = states.get(keys.BUTTON_STATES)[rows].numpy() if is_scene else None
            yield slot, states.get(keys.QPOS)[rows].numpy(), states.get(keys.QVEL)[rows].numpy(), buttons

    bar = tqdm(total=stored, initial=stored - len(pending), desc=f"render {name}", unit="ep", disable=not progress)
    pool = None
    if workers == 1:
        _start_worker(card["task"], image_size, look)
        results = map(_render_episode, jobs())
    else:
        pool = mp.get_context("spawn").Pool(
            workers, initializer=_start_worker, initargs=(card["task"], image_size, look)
        )
        results = pool.imap_unordered(_render_episode, jobs())
    try:
        for slot, pixels, labels in results:
            rows = TensorDict(
                {keys.PIXELS: torch.from_numpy(pixels), dk.ENTITY_LABELS: torch.from_numpy(labels)}, batch_size=[length]
            )
            rendition.commit(slot, rows)
            bar.update(1)
    finally:
        if pool is not None:
            pool.terminate()
        bar.close()
    card = load_card(root)
    card["renditions"][name] = {"image_size": image_size, "look": look, "episodes": len(rendition.card["done_slots"])}
    write_json_atomic(root / CARD, card)
    return rendition.card
