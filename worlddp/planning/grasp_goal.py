"""Grasp-first planning on the entity-state track (not in the paper).

From a start where the gripper holds nothing, the search on a world model trained on little play data
mostly buys a chunk that the model imagines carrying the cube while the real cube stays put (README, "What
has been tried": the first-plan phantoms). With grasp-first, such a start is planned towards a grasp
instead: the state in which the gripper holds the stage's object where it lies now, every object staying
where it is, so that an imagined carry costs rather than pays. The goal's own plan starts from the first
observation in which the contact head sees the object held.

On the scene the same plan is a reach: the gripper where the play data touches the object (``REACHES``,
measured by ``benchmarks/reach_statistics.py``): on a button's top, closed; at the drawer's or the window's
handle, turned to it. Where that is comes from the entity layout's anchors (``EntityLayout.reach_points``).
A reach is done when the contact head sees the object touched or, as the head misses many of the scene's
touches, when the end effector is within ``Reach.near`` of the reach position (``GraspGoal.at_reach``); a
cube's grasp only when it is seen held.

A grasp plan is the one plan whose cost scores the robot's slot and not the background's
(``is_grasp_plan``; the image-embedding cost scores both, and cannot be combined with grasp-first).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn as nn

from worlddp.envs.entities import EntityLayout
from worlddp.modules.state_encoders import EntityStateEncoder
from worlddp.planning.cost import FIRST_OBJECT_SLOT

ROBOT_SLOT, BACKGROUND_SLOT = 0, 1
POSITION, SIN_YAW, COS_YAW, CLOSURE, VELOCITY = slice(0, 3), 3, 4, 5, slice(6, 9)  # robot token columns
CUBE_POSITION = slice(0, 3)
GRASP_CLOSURE = 0.56  # gripper_state while it holds a cube: mean over the contact frames of state-cube-single's
#                       play (std 0.02; the end effector is then a median 5 mm from the cube's centre)
HELD = 0.5  # contact probability above which an object counts as held
REACHED = 0.03  # metres: an end effector this near a button's or handle's reach position has reached it


@dataclass(frozen=True)
class Reach:
    """The gripper where play data touches one kind of object: the end effector's ``offset`` (m) from the
    object's reach point, its closure and, for a handle, its yaw modulo a half turn (None: the yaw is kept).
    ``near`` (m): an end effector this near the reach position has reached the object (None: only a seen
    contact says so, as for a cube, which must be held)."""

    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    closure: float = GRASP_CLOSURE
    yaw: float | None = None
    near: float | None = None


# Medians over the contact frames of state-scene-direct's play (120 000 frames, 2026-12-23; the command in the
# module docstring; a yaw's in the range of the two where it does not wrap): a button is pressed with the
# gripper closed; the handles are met turned to them (drawer -0.02 rad, window 1.59), the gripper half closed.
# A button's offset: the mean of the two buttons' z medians (-0.009, -0.005); their x, y medians, within 3 mm, as 0.
REACHES = {
    "cube": Reach(),
    "button": Reach(offset=(0.0, 0.0, -0.007), closure=0.96, near=REACHED),
    "drawer": Reach(offset=(0.002, -0.016, 0.006), closure=0.66, yaw=0.0, near=REACHED),
    "window": Reach(offset=(0.0, -0.004, -0.004), closure=0.56, yaw=math.pi / 2, near=REACHED),
}


def reaches_of(objects) -> list[Reach]:
    """Each object's ``Reach``, by its kind (``cube_1`` -> ``REACHES["cube"]``)."""
    return [REACHES[name.partition("_")[0]] for name in objects]


def grasp_mask(num_slots: int) -> torch.Tensor:
    """(N,) the slots a grasp plan's cost scores: the robot's and every object's."""
    mask = torch.zeros(num_slots)
    mask[ROBOT_SLOT], mask[FIRST_OBJECT_SLOT:] = 1.0, 1.0
    return mask


def is_grasp_plan(target_mask: torch.Tensor) -> torch.Tensor:
    """(..., N) the target masks plans were made with -> (...) bool: the plans made towards a grasp."""
    return (target_mask[..., ROBOT_SLOT] > 0) & (target_mask[..., BACKGROUND_SLOT] == 0)


def nearest_half_turn(yaw: torch.Tensor, towards: torch.Tensor) -> torch.Tensor:
    """(R,) yaws -> (R,) the angle ``towards`` + k pi nearest to each: a parallel gripper meets a handle
    the same way from either side."""
    return towards + math.pi * torch.round((yaw - towards) / math.pi)


class GraspGoal(nn.Module):
    """Entity tokens (R, N, 9) and the object to grasp (R,) -> (R, N, 9) the grasp state: the same state with
    the end effector where the play data touches the object (``REACHES``), the gripper closed as it is
    there, at rest.

    Args:
        encoder: the ``EntityStateEncoder`` whose normalisation the tokens carry.
        layout: the task's ``EntityLayout`` (its anchors place the scene's handles and buttons); None: every
            object is a cube, reached at its centre.
        first: the objects (indices) that are grasped or reached before their goal is planned for; None:
            every one. The others are planned towards their goal from any start.
    """

    def __init__(self, encoder: EntityStateEncoder, layout: EntityLayout | None = None, first=None):
        super().__init__()
        self.encoder, self.layout = encoder, layout
        kinds = ["cube"] * (encoder.slot_shape[0] - FIRST_OBJECT_SLOT) if layout is None else layout.entities[2:]
        reaches = reaches_of(kinds)
        planned_first = torch.zeros(len(kinds), dtype=torch.bool)
        planned_first[slice(None) if first is None else list(first)] = True
        self.register_buffer("first", planned_first)  # (O,) bool
        self.register_buffer("offsets", torch.tensor([r.offset for r in reaches]))  # (O, 3)
        self.register_buffer("closures", torch.tensor([r.closure for r in reaches]))  # (O,)
        self.register_buffer("turns", torch.tensor([r.yaw is not None for r in reaches]))  # (O,) bool
        self.register_buffer("yaws", torch.tensor([r.yaw or 0.0 for r in reaches]))  # (O,)
        self.register_buffer("nears", torch.tensor([r.near or 0.0 for r in reaches]))  # (O,) 0: never by distance

    def reach_positions(self, raw: torch.Tensor) -> torch.Tensor:
        """(..., N, 9) raw features in metres -> (..., O, 3): where the end effector reaches each object."""
        points = raw[..., FIRST_OBJECT_SLOT:, CUBE_POSITION] if self.layout is None else self.layout.reach_points(raw)
        return points + self.offsets

    def reach_distances(self, raw: torch.Tensor) -> torch.Tensor:
        """(..., N, 9) raw features in metres -> (..., O): the end effector's distance to each reach position."""
        return (raw[..., ROBOT_SLOT, None, POSITION] - self.reach_positions(raw)).norm(dim=-1)

    def at_reach(self, tokens: torch.Tensor) -> torch.Tensor:
        """(R, N, 9) entity tokens -> (R, O) bool: the objects whose reach position the end effector is
        within ``Reach.near`` of (never a cube's)."""
        return self.reach_distances(self.encoder.features(tokens)) < self.nears

    def forward(self, tokens: torch.Tensor, objects: torch.Tensor) -> torch.Tensor:
        raw = self.encoder.features(tokens)  # (R, N, 9) in metres
        rows = torch.arange(len(tokens), device=tokens.device)
        robot = raw[:, ROBOT_SLOT].clone()  # (R, 9)
        robot[:, POSITION] = self.reach_positions(raw)[rows, objects]
        robot[:, CLOSURE] = self.closures[objects]
        turn = self.turns[objects]  # (R,)
        yaw = nearest_half_turn(torch.atan2(robot[:, SIN_YAW], robot[:, COS_YAW]), self.yaws[objects])
        robot[:, SIN_YAW] = torch.where(turn, yaw.sin(), robot[:, SIN_YAW])
        robot[:, COS_YAW] = torch.where(turn, yaw.cos(), robot[:, COS_YAW])
        robot[:, VELOCITY] = 0.0
        raw[:, ROBOT_SLOT] = robot
        return self.encoder(raw)
