"""Evaluation suites cut from play data: start at a stored frame of a held-out episode, goal = the stored
state ``offset`` steps later (the DP baselines' "reach the state 40 steps ahead" check)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from tensordict import TensorDict

from worlddp.data.dataset import PlayData
from worlddp.data.storage import STATES
from worlddp.envs import get_task, keys
from worlddp.envs.episodes import Episode
from worlddp.envs.state import SimState
from worlddp.envs.suites import EpisodeSuite

MAX_TRIES_PER_EPISODE = 50


def _state(columns: TensorDict, row: int) -> SimState:
    buttons = columns.get(keys.BUTTON_STATES, None)
    return SimState(
        qpos=columns.get(keys.QPOS)[row].double().numpy(),
        qvel=columns.get(keys.QVEL)[row].double().numpy(),
        button_states=None if buttons is None else buttons[row].numpy().astype(np.int64),
    )


def play_suite(
    root: str | Path, offset: int = 40, num_episodes: int = 50, split: str = "val", seed: int = 0
) -> EpisodeSuite:
    """``num_episodes`` (stored frame, stored frame ``offset`` steps later) pairs of ``split`` episodes whose
    start does not already satisfy the goal (paper criterion), drawn with ``seed``."""
    data = PlayData(root)
    if not 1 <= offset < data.episode_len:
        raise ValueError(
            f"offset={offset} must be in 1..{data.episode_len - 1} (the episode length is {data.episode_len})"
        )
    slots = data.slots(split).numpy()
    if len(slots) == 0:
        raise ValueError(f"{root} has no {split} episodes (every tenth episode id is held out; collect at least 10)")
    spec = get_task(data.task)
    columns = TensorDict.load_memmap(Path(root) / STATES)
    rng = np.random.default_rng(seed)
    sim = spec.make_simulator(image_size=64, look="fast")
    episodes = []
    try:
        for _ in range(num_episodes * MAX_TRIES_PER_EPISODE):
            if len(episodes) == num_episodes:
                break
            row = int(rng.choice(slots)) * data.episode_len + int(rng.integers(0, data.episode_len - offset))
            episode = Episode(_state(columns, row), _state(columns, row + offset))
            sim.set_state(episode.goal)
            goal = sim.object_state()
            sim.set_state(episode.start)
            if not spec.success(sim.object_state(), goal).success:
                episodes.append(episode)
    finally:
        sim.close()
    if len(episodes) < num_episodes:
        raise RuntimeError(
            f"only {len(episodes)} of {num_episodes} unsolved (frame, frame + {offset}) pairs found in {root}"
        )
    return EpisodeSuite(
        task=spec.name, seed=seed, episodes=episodes, provenance={"kind": "play", "data": str(root), "offset": offset}
    )
