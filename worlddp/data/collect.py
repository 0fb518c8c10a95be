"""The state pass: play episodes through TorchRL collectors into a dataset directory, resumably.

The dataset holds the first ``episodes`` healthy episode ids (0, 1, 2, ... skipping rejected scene
episodes), whatever the number of workers and however often the run was interrupted: each episode is a
function of (seed, task, id) only, every pass attempts the smallest ids not yet stored or rejected, and
extra work a pass needs to keep workers in step runs on throwaway padding ids.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from functools import partial
from pathlib import Path

import torch
from tensordict import TensorDictBase
from tqdm import tqdm

from worlddp.collectors import make_collector
from worlddp.data import keys as dk
from worlddp.data.play_env import PlayEnv
from worlddp.data.play_policy import ORACLE_KINDS, PLANNER, REPLAY, ActionReplayPolicy, OraclePlayPolicy
from worlddp.data.storage import (
    CARD,
    STATES,
    SlotStore,
    check_same_config,
    load_card,
    new_card,
    update_counts,
    write_json_atomic,
)
from worlddp.envs import keys
from worlddp.envs.tasks import get_task

PLAY_KINDS = (*ORACLE_KINDS, REPLAY, PLANNER)
PADDING_ID_BASE = 2**40  # episode ids at or above this are padding and never stored
_NOT_STORED = (dk.ORACLE_INFO, "done", "terminated", "truncated", "next", "collector")


@dataclass(frozen=True)
class CollectionConfig:
    """What determines the content of a play dataset (a directory refuses any other)."""

    task: str
    episodes: int
    episode_len: int = 200
    seed: int = 0
    oracle: str = "plan"
    noise: float = 0.1
    replay_from: str | None = None  # oracle=replay: the play dataset whose recorded actions are replayed
    starts_from: str | None = None  # a play dataset whose train frames start the episodes (None: OGBench's reset)
    goal_offset: int = 100  # with starts_from: steps from a start frame to its goal frame
    # oracle=planner: the world model that plans, {dynamics_run, contact_run, planner: PlannerConfig fields}
    planner_from: dict | None = None

    def __post_init__(self):
        get_task(self.task)
        if self.episodes < 1 or self.episode_len < 2:
            raise ValueError(f"episodes={self.episodes} and episode_len={self.episode_len} must be >= 1 and >= 2")
        if self.oracle not in PLAY_KINDS:
            raise ValueError(f"oracle={self.oracle!r} is not one of {PLAY_KINDS}")
        if (self.oracle == REPLAY) != (self.replay_from is not None):
            raise ValueError(
                f"oracle={self.oracle!r} with replay_from={self.replay_from!r}: oracle=replay needs "
                "replay_from=PLAY_DIR (the dataset whose actions it replays), and only it takes one"
            )
        if (self.oracle == PLANNER) != (self.planner_from is not None):
            raise ValueError(
                f"oracle={self.oracle!r} with planner_from={self.planner_from!r}: oracle=planner needs "
                "dynamics_run=RUN/dynamics (the world model whose plans it plays), and only it takes one"
            )
        if self.oracle == PLANNER and self.starts_from is None:
            raise ValueError(
                "oracle=planner plans from play frames towards the frames goal_offset steps later: pass "
                "starts_from=PLAY_DIR (the world model's own play data)"
            )
        if not (math.isfinite(self.noise) and self.noise >= 0):
            raise ValueError(
                f"noise={self.noise} must be a finite number >= 0 (the oracles' noise level; OGBench uses 0.1)"
            )


def scene_episode_is_healthy(cube_pos: torch.Tensor) -> bool:
    """OGBench's health check: the cube stays in view unless it is in the drawer.

    ``cube_pos``: (L, 1, 3) positions over the episode."""
    y, z = cube_pos[:, 0, 1], cube_pos[:, 0, 2]
    too_far_right = (y >= 0.29).any()
    too_far_left_outside_drawer = ((y <= -0.3) & ((z < 0.06) | (z > 0.08))).any()
    return not bool(too_far_right or too_far_left_outside_drawer)


def split_episodes(batch: TensorDictBase, episode_len: int) -> dict[int, TensorDictBase]:
    """Complete episodes of a collector batch, keyed by id, each (L,) rows in step order."""
    flat = batch.reshape(-1)
    ids = flat[dk.EPISODE].squeeze(-1)
    out = {}
    for episode in ids.unique().tolist():
        rows = flat[ids == episode]
        rows = rows[rows[dk.STEP].squeeze(-1).argsort()]
        if rows.shape[0] != episode_len or not torch.equal(rows[dk.STEP].squeeze(-1), torch.arange(episode_len)):
            raise RuntimeError(f"episode {episode} arrived incomplete ({rows.shape[0]} of {episode_len} steps)")
        out[int(episode)] = rows.exclude(*_NOT_STORED)
    return out


class PlayWriter:
    """Owns a dataset directory during the state pass: checks its config, stores and commits episodes."""

    def __init__(self, root: str | Path, config: CollectionConfig):
        self.root = Path(root)
        self.config = config
        requested = asdict(config)
        task = requested.pop("task")
        if (self.root / CARD).exists():
            card = load_card(self.root)
            # a field the card lacks was added since it was written: it was collected with that field's default
            defaults = {f.name: f.default for f in fields(CollectionConfig)}
            existing = defaults | {"task": card["task"], **card["collection"]}
            check_same_config(existing, {"task": task, **requested}, self.root)
        else:
            self.root.mkdir(parents=True, exist_ok=True)
            card = new_card(task, requested)
            update_counts(card)
            write_json_atomic(self.root / CARD, card)
        self.card = card
        self.store = SlotStore(self.root / STATES, config.episodes, config.episode_len, len(card["episode_ids"]))

    @property
    def done(self) -> int:
        return len(self.card["episode_ids"])

    def pending(self) -> list[int]:
        """The smallest ids neither stored nor rejected, as many as are still missing."""
        seen = set(self.card["episode_ids"]) | set(self.card["rejected_ids"])
        out, candidate = [], 0
        while len(out) < self.config.episodes - self.done:
            if candidate not in seen:
                out.append(candidate)
            candidate += 1
        return out

    def commit(self, episodes: dict[int, TensorDictBase], attempted: list[int]) -> int:
        """Store the healthy episodes among ``attempted`` (in id order), record the rejected ones, then
        replace the card. Returns how many were stored."""
        stored = 0
        for episode in sorted(attempted):
            rows = episodes[episode]
            if get_task(self.config.task).is_scene and not scene_episode_is_healthy(rows.get(keys.CUBE_POS)):
                self.card["rejected_ids"].append(episode)
                continue
            first_row = self.done * self.config.episode_len
            rows.set(dk.ROW, torch.arange(first_row, first_row + self.config.episode_len).unsqueeze(-1))
            self.store.write(self.done, rows)
            self.card["episode_ids"].append(episode)  # listed in memory; on disk only with the card below
            stored += 1
        update_counts(self.card)
        write_json_atomic(self.root / CARD, self.card)
        return stored


def _worker_lists(ids: list[int], workers: int) -> list[list[int]]:
    """Round-robin ids over workers, each list padded to the same length with throwaway ids."""
    lists = [ids[w::workers] for w in range(workers)]
    length = max(len(lst) for lst in lists)
    pad = iter(range(PADDING_ID_BASE, PADDING_ID_BASE + workers * length))
    return [lst + [next(pad) for _ in range(length - len(lst))] for lst in lists]


def _make_collector(
    config: CollectionConfig, lists: list[list[int]], backend: str, options: dict | None, policy_factory
):
    starts = dict(starts_from=config.starts_from, goal_offset=config.goal_offset)
    env_fns = [partial(PlayEnv, config.task, lst, config.episode_len, config.seed, **starts) for lst in lists]
    if config.oracle == REPLAY:
        policy_factory = partial(ActionReplayPolicy, config.task, config.seed, config.replay_from)
    elif config.oracle != PLANNER:  # oracle=planner: collect() was given its factory
        policy_factory = partial(OraclePlayPolicy, config.task, config.seed, config.oracle, config.noise)
    return make_collector(
        env_fns,
        policy_factory=policy_factory,
        frames_per_worker=config.episode_len,  # one whole episode per worker per batch
        rounds=len(lists[0]),
        backend=backend,
        options=options,
        auto_register_policy_transforms=False,
    )


def collect(
    root: str | Path,
    config: CollectionConfig,
    workers: int = 1,
    progress: bool = True,
    backend: str = "process",
    options: dict | None = None,
    policy_factory=None,
) -> dict:
    """Collect (or finish collecting) the play dataset of ``config`` into ``root`` with ``workers`` workers
    of a ``worlddp.collectors`` backend (``options``: the backend's own); returns the card. ``oracle=planner``
    needs the ``policy_factory`` that builds its planner in each worker."""
    if workers < 1:
        raise ValueError(f"workers={workers} must be at least 1")
    if (config.oracle == PLANNER) != (policy_factory is not None):
        raise ValueError(
            f"oracle={config.oracle!r}: only oracle=planner takes a policy_factory, and it needs one, the world "
            "model's planner built in each worker (worlddp.runs.loaders.planner_play_factory(config), as "
            "recipes/collect.py does)"
        )
    writer = PlayWriter(root, config)
    bar = tqdm(
        total=config.episodes, initial=writer.done, desc=f"collect {config.task}", unit="ep", disable=not progress
    )
    while ids := writer.pending():
        lists = _worker_lists(ids, min(workers, len(ids)))
        collector = _make_collector(config, lists, backend, options, policy_factory)
        try:
            for batch in collector:
                episodes = split_episodes(batch, config.episode_len)
                attempted = [i for i in episodes if i < PADDING_ID_BASE]
                bar.update(writer.commit(episodes, attempted))
        finally:
            collector.shutdown()
    bar.close()
    return writer.card
