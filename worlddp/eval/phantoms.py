"""Phantom carries: moves a world model imagines carrying a cube that the simulator, given the same real
actions from the same state, leaves where it was (the exploit a planner finds in a world model on the
entity-state track). Scored here on the plans of an ``oracle=planner`` play dataset, whose episodes hold
the real chunks behind each plan and what really followed from them."""

from __future__ import annotations

from dataclasses import dataclass

import torch

from worlddp.data import keys as dk
from worlddp.data.dataset import PlayData
from worlddp.data.entity_states import frame_features, stored_features, task_layout
from worlddp.envs import keys
from worlddp.envs.tasks import get_task
from worlddp.planning.models import TrainedWorldModel
from worlddp.policy.grasp import graspable_entities

CARRIED, STILL = 0.05, 0.01  # m: a cube moved more than CARRIED was carried; less than STILL, it stayed


def phantom(imagined_move: torch.Tensor, real_move: torch.Tensor) -> torch.Tensor:
    """Whether each move (m) was imagined as a carry (> ``CARRIED``) and really left the cube (< ``STILL``)."""
    return (imagined_move > CARRIED) & (real_move < STILL)


def farthest_cube_move(before: torch.Tensor, after: torch.Tensor, cubes: list[int]) -> torch.Tensor:
    """(P,) the largest cube displacement (m) between entity features ``before`` and ``after`` (P, E, 9)."""
    return (after[:, cubes, :3] - before[:, cubes, :3]).norm(dim=-1).amax(-1)


@dataclass
class PlanFirstMoves:
    """The first move (one chunk of ``gap`` steps) of every plan in a plans dataset's episodes: episode
    ``slot`` (P,), ``plan`` (P,) its index in the episode, ``start_contact`` (P,) whether the gripper touched
    an object when it was made, and the farthest cube's move (m) ``imagined`` by the world model and
    ``real``, as played."""

    slot: torch.Tensor
    plan: torch.Tensor
    start_contact: torch.Tensor
    imagined: torch.Tensor
    real: torch.Tensor

    @property
    def phantom(self) -> torch.Tensor:
        return phantom(self.imagined, self.real)


def plans_of(data: PlayData) -> tuple[int, int]:
    """(gap, span): the env steps of one move and of one plan of ``oracle=planner`` dataset ``data``."""
    planner_from = data.card["collection"].get("planner_from")
    if planner_from is None:
        raise ValueError(
            f"{data.root} holds {data.card['collection']['oracle']!r} play, not a world model's plans: collect "
            "one with `python recipes/collect.py oracle=planner starts_from=PLAY_DIR dynamics_run=RUN/dynamics ...`"
        )
    planner = planner_from["planner"]
    return int(planner["gap"]), int(planner["gap"]) * int(planner["planning_horizon"])


@torch.no_grad()
def plan_first_moves(data: PlayData, wm: TrainedWorldModel, split: str = "all", batch: int = 256) -> PlanFirstMoves:
    """Every plan's first move in ``split``'s episodes of plans dataset ``data``, imagined by ``wm`` (one move
    of the played chunk's latent from the plan's start frame, as the planner imagined it) and as recorded."""
    if wm.task != data.task:
        raise ValueError(f"the world model models {wm.task}, the plans dataset {data.root} holds {data.task}")
    gap, span = plans_of(data)
    slots = data.slots(split)
    per_episode = (data.episode_len - gap) // span + 1  # plans whose first move the episode holds
    plan = torch.arange(per_episode).repeat(len(slots))  # (P,)
    slot = slots.repeat_interleave(per_episode)  # (P,)
    first = slot * data.episode_len + plan * span  # (P,) the row each plan was made at
    layout, cubes = task_layout(data.task), graspable_entities(data.task)
    is_scene = get_task(data.task).is_scene
    imagined, real, start_contact = [], [], []
    for rows in first.split(batch):
        start = data.storage[rows]  # the frames the plans were made at
        before = frame_features(layout, start, is_scene)  # (B, E, 9)
        after = stored_features(data, layout, rows + gap)
        chunk_rows = (rows[:, None] + torch.arange(gap)).reshape(-1)  # (B * gap,) the first move's rows
        chunks = data.storage[chunk_rows][dk.ACTION].reshape(len(rows), gap, -1).float()  # (B, gap, 5)
        latents = wm.model.encoder(chunks, torch.full((len(rows),), gap))  # (B, A)
        tokens = wm.state_encoder(before)[:, None]  # (B, 1, N, d)
        gaps = torch.full((len(rows), 1), float(gap))
        moved = wm.model.dynamics.rollout(tokens, latents[:, None], gaps)[:, 0]  # (B, N, d)
        moved = wm.state_encoder.features(moved)  # back to entity features
        imagined.append(farthest_cube_move(before, moved, cubes))
        real.append(farthest_cube_move(before, after, cubes))
        start_contact.append(start[keys.CONTACT].reshape(len(rows), -1).any(-1))
    return PlanFirstMoves(slot, plan, torch.cat(start_contact), torch.cat(imagined), torch.cat(real))
