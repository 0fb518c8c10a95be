"""``PlayFrameStarts``: episodes that start at a frame of another play dataset's train episodes, with the
frame ``goal_offset`` steps later as their goal: the kind of (start, goal) pair a trajectory suite holds,
drawn from the training play instead of held-out play.

Episode ``e`` starts at step ``t`` of the source's train slot ``s``, both from crc32(seed/task/e), so an
episode is the same whichever worker collects it and however often collection is resumed.
"""

from __future__ import annotations

import zlib
from pathlib import Path

import numpy as np
import torch

from worlddp.data.dataset import PlayData
from worlddp.envs import keys
from worlddp.envs.state import SimState
from worlddp.envs.tasks import get_task


class PlayFrameStarts:
    """Start states and goal rows of episodes started at ``source``'s train frames.

    Args:
        source: the play dataset directory (complete) whose train frames start the episodes.
        task: worlddp task name (the source's).
        seed: the collection seed.
        goal_offset: steps from a start frame to its goal frame in the same source episode.
    """

    def __init__(self, source: str | Path, task: str, seed: int, goal_offset: int):
        self.data = PlayData(source)
        if self.data.task != get_task(task).name:
            raise ValueError(f"starts_from={source} holds {self.data.task} play, not {task}: pass a {task} dataset")
        if not self.data.card["counts"].get("complete"):
            raise ValueError(
                f"starts_from={source} is not completely collected: finish it first (recipes/collect.py resumes), "
                "so that every episode starts at the same frame however often collection is resumed"
            )
        if not 1 <= goal_offset < self.data.episode_len:
            raise ValueError(
                f"goal_offset={goal_offset} must be in 1..{self.data.episode_len - 1} (the source's episodes have "
                f"{self.data.episode_len} steps)"
            )
        self.slots = self.data.slots("train")
        if not len(self.slots):
            raise ValueError(f"starts_from={source} has no train episode to start from")
        self.task, self.seed, self.goal_offset = self.data.task, int(seed), int(goal_offset)
        self.is_scene = get_task(task).is_scene

    def frame(self, episode: int) -> tuple[int, int]:
        """(source slot, step) of episode ``episode``'s start frame."""
        draw = zlib.crc32(f"{self.seed}/{self.task}/{episode}".encode())
        slot = int(self.slots[draw % len(self.slots)])
        step = zlib.crc32(f"{self.seed}/{self.task}/{episode}/step".encode())
        return slot, int(step % (self.data.episode_len - self.goal_offset))

    def row(self, episode: int, after: int = 0) -> int:
        """The stored row ``after`` steps past episode ``episode``'s start frame."""
        slot, step = self.frame(episode)
        return slot * self.data.episode_len + step + after

    def goal_row(self, episode: int) -> int:
        return self.row(episode, self.goal_offset)

    def start_state(self, episode: int) -> SimState:
        """The simulator state of the start frame (stored in float32: a start near, not at, play's)."""
        frame = self.data.storage[self.row(episode)]
        buttons = frame[keys.BUTTON_STATES].numpy().astype(np.int64) if self.is_scene else None
        as_double = lambda key: frame[key].to(torch.float64).numpy()  # noqa: E731
        return SimState(as_double(keys.QPOS), as_double(keys.QVEL), buttons)
