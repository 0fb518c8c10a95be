"""``PlayData``: a play dataset opened for training, as TorchRL replay buffers over memory maps."""

from __future__ import annotations

from pathlib import Path

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import LazyMemmapStorage, ReplayBuffer, TensorDictReplayBuffer
from torchrl.envs import Transform

from worlddp.data import keys as dk
from worlddp.data.render import rendition_name
from worlddp.data.samplers import DynamicsWindowSampler, FrameSampler, PolicyPairSampler
from worlddp.data.storage import (
    RENDITION_CARD,
    RENDITIONS,
    STATES,
    is_val_episode,
    load_card,
    read_json,
)
from worlddp.envs import keys

SPLITS = ("train", "val", "all")


class _JoinRows(Transform):
    """Adds the entries of row-aligned columns (a rendition, a feature cache) to each sampled row."""

    def __init__(self, columns: TensorDictBase):
        super().__init__()
        self.columns = columns

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        rows = tensordict.get(dk.ROW).squeeze(-1)
        tensordict.update(self.columns[rows.reshape(-1)].reshape(rows.shape))
        return tensordict


class _DynamicsChunks(Transform):
    """Reshapes flat window rows to (B, n) and adds the action chunk from each frame to the next:
    ``action_chunk`` (B, n, window - 1, 5), zero-padded, and ``chunk_len`` (B, n), 0 for the last frame."""

    def __init__(self, actions: torch.Tensor, n_frames: int, max_len: int):
        super().__init__()
        self.actions, self.n_frames, self.max_len = actions, n_frames, max_len

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        td = tensordict.reshape(-1, self.n_frames)
        rows = td.get(dk.ROW).squeeze(-1)  # (B, n)
        lengths = torch.zeros_like(rows)
        lengths[:, :-1] = rows[:, 1:] - rows[:, :-1]
        offsets = torch.arange(self.max_len)
        valid = offsets < lengths[..., None]  # (B, n, max_len)
        index = torch.where(valid, rows[..., None] + offsets, rows[..., None])
        chunk = self.actions[index.reshape(-1)].reshape(*index.shape, -1) * valid[..., None]
        td.set(dk.ACTION_CHUNK, chunk)
        td.set(dk.CHUNK_LEN, lengths)
        return td


class _PolicyChunks(Transform):
    """Turns flat (current, goal) rows into a (B,) batch of current frames with the goal frame under
    ``goal``, ``goal_offset`` k, the ``horizon``-step ``action_chunk`` from the current frame
    (zero after the goal) and ``action_is_pad``."""

    def __init__(self, actions: torch.Tensor, horizon: int):
        super().__init__()
        self.actions, self.horizon = actions, horizon

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        pairs = tensordict.reshape(-1, 2)
        current, goal = pairs[:, 0].clone(), pairs[:, 1]
        rows = current.get(dk.ROW).squeeze(-1)
        k = goal.get(dk.ROW).squeeze(-1) - rows  # (B,)
        steps = torch.arange(self.horizon)
        pad = steps >= k[:, None]  # (B, H): actions after the goal frame are padding
        index = torch.where(pad, rows[:, None], rows[:, None] + steps)
        chunk = self.actions[index.reshape(-1)].reshape(*index.shape, -1) * ~pad[..., None]
        current.set("goal", goal)
        current.set(dk.GOAL_OFFSET, k)
        current.set(dk.ACTION_CHUNK, chunk)
        current.set(dk.ACTION_IS_PAD, pad)
        return current


class PlayData:
    """A play dataset directory opened for reading (nothing is read into memory up front).

    Args:
        root: the dataset directory.
        rendition: ``(image_size, look)`` or a rendition name such as ``"64px-fast"`` to join pixels and
            entity labels to every sample; None for state keys only.
    """

    def __init__(self, root: str | Path, rendition: str | tuple[int, str] | None = None):
        self.root = Path(root)
        self.card = load_card(self.root)
        self.task = self.card["task"]
        self.episode_len = self.card["collection"]["episode_len"]
        self.episode_ids = list(self.card["episode_ids"])
        if not self.episode_ids:
            raise ValueError(f"{self.root} holds no finished episode yet; run recipes/collect.py on it first")
        capacity = self.card["collection"]["episodes"] * self.episode_len
        self.storage = LazyMemmapStorage(capacity, scratch_dir=self.root / STATES, existsok=True)
        self.storage.loads(self.root / STATES)  # zero-copy memory maps
        self._columns = TensorDict.load_memmap(self.root / STATES)
        self.rendition = None if rendition is None else self._open_rendition(rendition)
        self.rendition_name = (
            None if rendition is None else (rendition if isinstance(rendition, str) else rendition_name(*rendition))
        )
        self._joined = [] if self.rendition is None else [self.rendition]

    def join(self, columns: TensorDictBase) -> None:
        """Add row-aligned columns (e.g. ``open_features(...)``) to the samples of buffers made from now on."""
        self._joined.append(columns)

    def _open_rendition(self, rendition) -> TensorDictBase:
        name = rendition if isinstance(rendition, str) else rendition_name(*rendition)
        directory = self.root / RENDITIONS / name
        if not (directory / RENDITION_CARD).is_file():
            known = (
                sorted(p.name for p in (self.root / RENDITIONS).glob("*")) if (self.root / RENDITIONS).exists() else []
            )
            raise FileNotFoundError(
                f"{self.root} has no rendition {name!r} (it has {known or 'none'}); make it with "
                f"`python recipes/render.py data={self.root} image_size=... look=...`"
            )
        done = set(read_json(directory / RENDITION_CARD)["done_slots"])
        missing = sorted(set(range(len(self.episode_ids))) - done)
        if missing:
            raise ValueError(
                f"rendition {name} of {self.root} covers {len(done)} of {len(self.episode_ids)} episodes; "
                "run recipes/render.py again with the same arguments to finish it"
            )
        return TensorDict.load_memmap(directory)

    def gather(self, rows: torch.Tensor) -> TensorDictBase:
        """The stored and joined entries of the given rows, read into memory."""
        out = self.storage[rows]
        for columns in self._joined:
            out.update(columns[rows])
        return out

    def __len__(self) -> int:
        return len(self.episode_ids) * self.episode_len

    def slots(self, split: str = "train") -> torch.Tensor:
        """Episode slots of ``split`` (``train``, ``val`` or ``all``): 10 % of episode ids are val."""
        if split not in SPLITS:
            raise ValueError(f"split={split!r} is not one of {SPLITS}")
        return torch.tensor(
            [s for s, e in enumerate(self.episode_ids) if split == "all" or (split == "val") == is_val_episode(e)],
            dtype=torch.long,
        )

    @property
    def held_out_split(self) -> str:
        """``val``, or ``train`` when the dataset holds no validation episode (tiny datasets): the split
        validation and evaluation samples come from."""
        return "val" if len(self.slots("val")) else "train"

    def _buffer(self, sampler, batch_size: int, *transforms: Transform) -> ReplayBuffer:
        if batch_size < 1:
            raise ValueError(f"batch_size={batch_size} must be at least 1")
        # Transforms that regroup rows (windows, pairs) change the batch shape, which TensorDictReplayBuffer's
        # per-row metadata cannot follow: those buffers are plain ReplayBuffers over the same storage.
        kind = ReplayBuffer if transforms else TensorDictReplayBuffer
        buffer = kind(storage=self.storage, sampler=sampler, batch_size=batch_size)
        for columns in self._joined:
            buffer.append_transform(_JoinRows(columns))
        for transform in transforms:
            buffer.append_transform(transform)
        return buffer

    def frames(self, batch_size: int, split: str = "train") -> TensorDictReplayBuffer:
        """Single frames with their state, contact labels (and pixels and entity labels)."""
        return self._buffer(FrameSampler(self.slots(split), self.episode_len), batch_size)

    def dynamics_windows(
        self, batch_size: int, split: str = "train", n_frames: int = 5, window: int = 100, stride: int | None = None
    ) -> ReplayBuffer:
        """``batch_size`` windows of ``n_frames`` increasing frames within ``window`` steps (or every
        ``stride`` steps): (B, n) samples."""
        if stride is None and window > self.episode_len:
            raise ValueError(
                f"dynamics window={window} steps is longer than the episodes of {self.root} ({self.episode_len} "
                "steps): "
                f"pass dynamics.window <= {self.episode_len} or collect longer episodes (episode_len=)"
            )
        sampler = DynamicsWindowSampler(self.slots(split), self.episode_len, n_frames, window, stride)
        max_len = stride if stride is not None else min(window, self.episode_len) - 1
        chunks = _DynamicsChunks(self._columns.get(dk.ACTION), n_frames, max_len)
        return self._buffer(sampler, batch_size * n_frames, chunks)

    def policy_pairs(
        self,
        batch_size: int,
        split: str = "train",
        horizon: int = 40,
        focus_rows: torch.Tensor | None = None,
        focus_fraction: float = 0.0,
    ) -> ReplayBuffer:
        """``batch_size`` (current, goal within ``horizon`` steps) pairs with the action chunk: (B,) samples;
        a ``focus_fraction`` of them straddle one of ``focus_rows`` (``PolicyPairSampler``)."""
        if horizon >= self.episode_len:
            raise ValueError(
                f"policy horizon={horizon} needs episodes longer than {horizon} steps, but {self.root} has "
                f"{self.episode_len}: "
                f"pass policy.horizon < {self.episode_len} or collect longer episodes (episode_len=)"
            )
        sampler = PolicyPairSampler(self.slots(split), self.episode_len, horizon, focus_rows, focus_fraction)
        return self._buffer(sampler, batch_size * 2, _PolicyChunks(self._columns.get(dk.ACTION), horizon))

    def contact_rows(self, objects: list[int]) -> torch.Tensor:
        """The rows (flat indices) of every frame in which the gripper touches one of ``objects`` (indices
        into the task's objects, the order of the ``contact`` labels)."""
        contact = self._columns.get(keys.CONTACT)[: len(self)]  # (rows, O)
        return contact[:, objects].any(-1).nonzero().squeeze(-1)

    def action_chunks(self, count: int, length: int, split: str = "train", seed: int = 0) -> torch.Tensor:
        """``count`` chunks (count, length, 5) of ``length`` consecutive stored actions inside one episode,
        drawn with ``seed`` (the planners' prior over latent actions and the seeds' yaw and gripper)."""
        rows = self.chunk_rows(count, length, split, seed)
        return self._columns.get(dk.ACTION)[rows.reshape(-1)].reshape(count, length, -1).float()

    def episode_actions(self, slot: int) -> torch.Tensor:
        """(L, 5) the stored actions of episode slot ``slot``."""
        start = slot * self.episode_len
        return self._columns.get(dk.ACTION)[start : start + self.episode_len]

    def chunk_rows(self, count: int, length: int, split: str = "train", seed: int = 0) -> torch.Tensor:
        """The stored rows (count, length) of the chunks ``action_chunks`` draws with the same arguments."""
        if not 1 <= length < self.episode_len:
            raise ValueError(
                f"chunks of {length} actions must be in 1..{self.episode_len - 1} (the episode length is "
                f"{self.episode_len})"
            )
        slots = self.slots(split)
        slots = slots if len(slots) else self.slots("all")
        generator = torch.Generator().manual_seed(seed)
        episode = slots[torch.randint(len(slots), (count,), generator=generator)]
        first = torch.randint(self.episode_len - length + 1, (count,), generator=generator)
        return (episode * self.episode_len + first)[:, None] + torch.arange(length)  # (count, length)

    def cube_move_frequency(self, gap: int, threshold: float) -> float:
        """Fraction of the ``gap``-step moves from steps 0, ``gap``, 2 ``gap``, ... of each episode in which
        some cube moves more than ``threshold`` metres."""
        if not 1 <= gap < self.episode_len:
            raise ValueError(f"gap={gap} must be in 1..{self.episode_len - 1} (episodes of {self.episode_len} steps)")
        cubes = self._columns.get(keys.CUBE_POS)[: len(self)]
        cubes = cubes.reshape(len(self.episode_ids), self.episode_len, *cubes.shape[1:])  # (episodes, L, cubes, 3)
        ends = cubes[:, gap::gap]
        starts = cubes[:, : ends.shape[1] * gap : gap]
        return ((ends - starts).norm(dim=-1) > threshold).any(-1).float().mean().item()

    def contact_frequency(self) -> torch.Tensor:
        """(num_objects,) fraction of stored frames in which the gripper touches each object."""
        return self._columns.get(keys.CONTACT)[: len(self)].float().mean(0)
