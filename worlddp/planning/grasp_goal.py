"""Grasp-first planning on the entity-state track (not in the paper).

From a start where the gripper holds nothing, the search on a world model trained on little play data
mostly buys a chunk that the model imagines carrying the cube while the real cube stays put (README, "What
has been tried": the first-plan phantoms). With grasp-first, such a start is planned towards a grasp
instead: the state in which the gripper holds the stage's object where it lies now, every object staying
where it is, so that an imagined carry costs rather than pays. The goal's own plan starts from the first
observation in which the contact head sees the object held.

A grasp plan is the one plan whose cost scores the robot's slot and not the background's
(``is_grasp_plan``; the image-embedding cost scores both, and cannot be combined with grasp-first).
"""

from __future__ import annotations

import torch
import torch.nn as nn

from worlddp.modules.state_encoders import EntityStateEncoder
from worlddp.planning.cost import FIRST_OBJECT_SLOT

ROBOT_SLOT, BACKGROUND_SLOT = 0, 1
POSITION, CLOSURE, VELOCITY = slice(0, 3), 5, slice(6, 9)  # robot token columns (worlddp.envs.entities)
CUBE_POSITION = slice(0, 3)
GRASP_CLOSURE = 0.56  # gripper_state while it holds a cube: mean over the contact frames of state-cube-single's
#                       play (std 0.02; the end effector is then a median 5 mm from the cube's centre)
HELD = 0.5  # contact probability above which an object counts as held


def grasp_mask(num_slots: int) -> torch.Tensor:
    """(N,) the slots a grasp plan's cost scores: the robot's and every object's."""
    mask = torch.zeros(num_slots)
    mask[ROBOT_SLOT], mask[FIRST_OBJECT_SLOT:] = 1.0, 1.0
    return mask


def is_grasp_plan(target_mask: torch.Tensor) -> torch.Tensor:
    """(..., N) the target masks plans were made with -> (...) bool: the plans made towards a grasp."""
    return (target_mask[..., ROBOT_SLOT] > 0) & (target_mask[..., BACKGROUND_SLOT] == 0)


class GraspGoal(nn.Module):
    """Entity tokens (R, N, 9) and the object to grasp (R,) -> (R, N, 9) the grasp state: the same state with
    the end effector at the object's centre, the gripper closed on it and at rest.

    Args:
        encoder: the ``EntityStateEncoder`` whose normalisation the tokens carry.
    """

    def __init__(self, encoder: EntityStateEncoder):
        super().__init__()
        self.encoder = encoder

    def forward(self, tokens: torch.Tensor, objects: torch.Tensor) -> torch.Tensor:
        raw = self.encoder.features(tokens)  # (R, N, 9) in metres
        rows = torch.arange(len(tokens), device=tokens.device)
        robot = raw[:, ROBOT_SLOT].clone()  # (R, 9)
        robot[:, POSITION] = raw[rows, FIRST_OBJECT_SLOT + objects, CUBE_POSITION]
        robot[:, CLOSURE] = GRASP_CLOSURE
        robot[:, VELOCITY] = 0.0
        raw[:, ROBOT_SLOT] = robot
        return self.encoder(raw)
