"""``GoalHold``: hold still at the goal (not in the paper), the hierarchical policy's last module.

The paper plans once and plays the plan's subgoals; our episodes run a fixed budget in an MPC loop, which
keeps acting after the goal is reached and can undo it (a button pressed a second time, a window slid on).
With the hold, wherever the observed states put every scored object at its goal the action is replaced by
one that keeps the end effector where it was when the goal was reached, with the yaw and the gripper
unchanged; it plays again as soon as an object leaves its goal. Success is still judged at the episode's
end. OGBench's actions are deltas from the measured pose, so a zero action stops the arm but does not fix
a pose against a contact pushing it: resting on a button, it can slide (episode 32 of ssd3's scene-direct
test suite slid 2.8 cm onto the other button under a zero action, README "Holding at the goal"). The held
action moves the end effector back by the offset it has drifted, at most a full action unit per axis.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.data import Unbounded

from worlddp.data import keys as dk
from worlddp.envs import keys
from worlddp.envs.simulator import TRANSLATION_PER_UNIT
from worlddp.policy.flat import flat_reader, write_flat
from worlddp.policy.hierarchical import object_distances
from worlddp.policy.keys import GOAL, HELD_POS, HOLDING, OBSERVED, START_DISTANCE

HOLD_RATIO = 0.01  # an object is at its goal when its slot's mean squared distance to the goal's is within this
#                    fraction of the largest scored start distance (a tenth of it as a distance)


def at_goal(
    slots: torch.Tensor, goal: torch.Tensor, start_distance: torch.Tensor, scored: list[int], ratio: float = HOLD_RATIO
) -> torch.Tensor:
    """(B, N, d) observed and goal slots, (B, O) the episode's start distances -> (B,) bool: every scored
    object within ``ratio`` x the largest scored start distance of its goal."""
    distance = object_distances(slots, goal)[:, scored]  # (B, S)
    reach = ratio * start_distance[:, scored].amax(-1, keepdim=True).clamp(min=1e-12)  # (B, 1)
    return (distance <= reach).all(-1)


def held_action(action: torch.Tensor, held_pos: torch.Tensor, ee_pos: torch.Tensor) -> torch.Tensor:
    """(B, A) actions, (B, 3) held and current end-effector positions -> (B, A): the move back to the held
    position in action units (clipped to [-1, 1]), yaw rate and gripper change zero."""
    hold = torch.zeros_like(action)
    hold[:, :3] = ((held_pos - ee_pos) / TRANSLATION_PER_UNIT).clamp(-1.0, 1.0)
    return hold


class GoalHold(TensorDictModuleBase):
    """Replaces the action by ``held_action`` where ``at_goal`` holds for the observed states, the episode's
    goal and start distances the ``SubgoalScheduler`` keeps; keeps the end-effector position of the step a
    hold began (``HELD_POS``) and writes ``HOLDING``. It observes every step.

    Args:
        scored: the objects the task's success looks at (``scored_objects``: not the scene's cube).
        ratio: see ``at_goal``.
    """

    def __init__(self, scored: list[int], ratio: float = HOLD_RATIO):
        super().__init__()
        if not scored:
            raise ValueError("scored must name at least one object to hold at its goal")
        if not ratio > 0:
            raise ValueError(f"ratio={ratio} must be > 0")
        self.scored, self.ratio = list(scored), float(ratio)
        self.in_keys = [OBSERVED, GOAL, START_DISTANCE, keys.EE_POS, HOLDING, HELD_POS, dk.ACTION]
        self.out_keys = [dk.ACTION, HOLDING, HELD_POS]

    @staticmethod
    def needs_observation(flat) -> torch.Tensor:
        """(B,) bool: every row, every step (the goal may be reached in the middle of a chunk)."""
        start = flat(START_DISTANCE)
        return torch.ones(len(start), dtype=torch.bool, device=start.device)

    def specs(self) -> dict:
        return {HOLDING: Unbounded((1,), dtype=torch.bool), HELD_POS: Unbounded((3,))}

    @torch.no_grad()
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        flat = flat_reader(tensordict)
        holding = at_goal(flat(OBSERVED), flat(GOAL), flat(START_DISTANCE), self.scored, self.ratio)  # (B,)
        ee_pos, was_holding = flat(keys.EE_POS), flat(HOLDING).reshape(-1)
        held_pos = torch.where((holding & was_holding)[:, None], flat(HELD_POS), ee_pos)  # (B, 3): kept while held
        action = flat(dk.ACTION)
        action = torch.where(holding[:, None], held_action(action, held_pos, ee_pos), action)
        write_flat(tensordict, {dk.ACTION: action, HOLDING: holding[:, None], HELD_POS: held_pos})
        return tensordict
