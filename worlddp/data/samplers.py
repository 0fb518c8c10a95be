"""TorchRL samplers over play datasets, each drawing frames of one episode only.

Episodes are fixed-length row blocks (slot k: rows [k L, (k + 1) L)), so "within one episode" is index
arithmetic: a sampler draws a slot among the allowed ones (a split) and steps inside it. Every sampler
returns flat row indices; the buffer's batch is reshaped by the caller (see ``PlayData``).
"""

from __future__ import annotations

from typing import Any

import torch
from torchrl.data.replay_buffers.samplers import Sampler


class _EpisodeSampler(Sampler):
    """Base: ``slots`` are the episode slots to draw from, ``episode_len`` their length."""

    requires_shared_state = False

    def __init__(self, slots: torch.Tensor, episode_len: int):
        self.slots = torch.as_tensor(slots, dtype=torch.long)
        self.episode_len = int(episode_len)
        if self.slots.numel() == 0:
            raise ValueError("no episodes to sample from (is the split empty? collect more episodes)")

    def _draw_slots(self, count: int) -> torch.Tensor:
        return self.slots[torch.randint(len(self.slots), (count,), generator=self._rng)]

    def _rand(self, *shape: int) -> torch.Tensor:
        return torch.rand(*shape, generator=self._rng)

    def _empty(self) -> None:
        return None

    def dumps(self, path) -> None:  # stateless: nothing to save
        return None

    def loads(self, path) -> None:
        return None

    def state_dict(self) -> dict[str, Any]:
        return {}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        return None


class FrameSampler(_EpisodeSampler):
    """Single frames, uniform over the allowed episodes' steps."""

    def sample(self, storage, batch_size: int) -> tuple[torch.Tensor, dict]:
        steps = torch.randint(self.episode_len, (batch_size,), generator=self._rng)
        return self._draw_slots(batch_size) * self.episode_len + steps, {}


class DynamicsWindowSampler(_EpisodeSampler):
    """``n_frames`` frames at random strictly increasing steps inside a ``window``-step span of one episode,
    or, with ``stride``, every ``stride`` steps (DINO-WM and LeWM train on fixed action chunks).

    ``batch_size`` counts frames and must be a multiple of ``n_frames``; rows come window by window.
    """

    def __init__(
        self, slots: torch.Tensor, episode_len: int, n_frames: int = 5, window: int = 100, stride: int | None = None
    ):
        super().__init__(slots, episode_len)
        if not 2 <= n_frames <= min(window, episode_len):
            raise ValueError(
                f"n_frames={n_frames} must be between 2 and min(window={window}, episode_len={episode_len})"
            )
        if stride is not None and not 1 <= stride * (n_frames - 1) < episode_len:
            raise ValueError(
                f"stride={stride} x (n_frames - 1) = {stride * (n_frames - 1)} must be in 1..episode_len - 1 = "
                f"{episode_len - 1}"
            )
        self.n_frames, self.window, self.stride = n_frames, window, stride

    def sample(self, storage, batch_size: int) -> tuple[torch.Tensor, dict]:
        if batch_size % self.n_frames:
            raise ValueError(f"batch_size={batch_size} is not a multiple of n_frames={self.n_frames}")
        count, n = batch_size // self.n_frames, self.n_frames
        if self.stride is not None:
            span = self.stride * (n - 1)
            first = (self._rand(count) * (self.episode_len - span)).long()
            steps = first[:, None] + self.stride * torch.arange(n)  # (count, n)
            return (self._draw_slots(count)[:, None] * self.episode_len + steps).reshape(-1), {}
        span = min(self.window, self.episode_len)
        # first frame: anywhere that leaves room for the n - 1 later ones in the episode
        first = (self._rand(count) * (self.episode_len - n + 1)).long()
        room = torch.clamp(self.episode_len - first, max=span) - 1  # later offsets in 1..room
        # n - 1 distinct offsets in 1..room: the smallest random keys among the valid positions
        keys = self._rand(count, span - 1)
        keys[torch.arange(span - 1) >= room[:, None]] = 2.0
        offsets = keys.topk(n - 1, dim=1, largest=False).indices.sort(dim=1).values + 1
        steps = torch.cat([first[:, None], first[:, None] + offsets], dim=1)  # (count, n), increasing
        return (self._draw_slots(count)[:, None] * self.episode_len + steps).reshape(-1), {}


class PolicyPairSampler(_EpisodeSampler):
    """(current, goal) frame pairs: step t and t + k with k uniform in 1..``horizon`` inside the episode.

    With ``focus_rows`` (flat rows of frames to learn from more often, e.g. contacts with rare objects) a
    ``focus_fraction`` of the pairs straddle one: a focus row f is drawn uniformly, t uniformly among the
    ``horizon`` steps before it and the goal among the steps from f to t + ``horizon``, so f lies in
    (t, t + k]. ``batch_size`` counts frames (2 per pair); rows come pair by pair.
    """

    def __init__(
        self,
        slots: torch.Tensor,
        episode_len: int,
        horizon: int = 40,
        focus_rows: torch.Tensor | None = None,
        focus_fraction: float = 0.0,
    ):
        super().__init__(slots, episode_len)
        if horizon < 1 or episode_len < 2:
            raise ValueError(f"horizon={horizon} must be >= 1 and episodes must have >= 2 steps")
        if not 0 <= focus_fraction <= 1:
            raise ValueError(f"focus_fraction={focus_fraction} must be in [0, 1]")
        self.horizon, self.focus_fraction = horizon, float(focus_fraction)
        self.focus_rows = None
        if focus_rows is not None:
            focus_rows = torch.as_tensor(focus_rows, dtype=torch.long)
            # a focus frame needs a step before it in its episode, and its episode in this sampler's slots
            keep = (focus_rows % self.episode_len > 0) & torch.isin(focus_rows // self.episode_len, self.slots)
            self.focus_rows = focus_rows[keep]
        if self.focus_fraction > 0 and (self.focus_rows is None or not len(self.focus_rows)):
            raise ValueError(
                f"focus_fraction={focus_fraction} but no focus frame lies in these episodes after their first "
                "step: give focus rows of this split or focus_fraction=0"
            )

    def sample(self, storage, batch_size: int) -> tuple[torch.Tensor, dict]:
        if batch_size % 2:
            raise ValueError(f"batch_size={batch_size} must be even (current and goal frame per pair)")
        count = batch_size // 2
        focused = round(count * self.focus_fraction)
        return torch.cat([self._uniform_pairs(count - focused), self._focus_pairs(focused)]), {}

    def _uniform_pairs(self, count: int) -> torch.Tensor:
        current = (self._rand(count) * (self.episode_len - 1)).long()
        max_k = torch.clamp(self.episode_len - 1 - current, max=self.horizon)
        k = 1 + (self._rand(count) * max_k).long()
        steps = torch.stack([current, current + k], dim=1)  # (count, 2)
        return (self._draw_slots(count)[:, None] * self.episode_len + steps).reshape(-1)

    def _focus_pairs(self, count: int) -> torch.Tensor:
        if count == 0:
            return torch.empty(0, dtype=torch.long)
        rows = self.focus_rows[torch.randint(len(self.focus_rows), (count,), generator=self._rng)]
        step = rows % self.episode_len  # (count,), >= 1
        earliest = torch.clamp(step - self.horizon, min=0)
        current = earliest + (self._rand(count) * (step - earliest)).long()  # in [step - H, step - 1]
        last = torch.clamp(current + self.horizon, max=self.episode_len - 1)  # the farthest goal allowed
        goal = step + (self._rand(count) * (last - step + 1)).long()  # in [step, last]
        first = rows - step
        return torch.stack([first + current, first + goal], dim=1).reshape(-1)
