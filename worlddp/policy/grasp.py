"""Wrist-camera grasp correction (paper, "Hierarchical Execution", after Chang et al. 2023): a TorchRL
module between the diffusion policy and the env that removes the residual offset between the gripper and
a cube before the gripper closes on it.

When the action it receives starts closing an open gripper, the correction holds the arm and the gripper
still and asks the env for a wrist view (``WRIST_REQUEST``; ``worlddp.envs.wrist.WristCamera`` renders it
into the next observation). From the view it back-projects the graspable objects' pixels to world points,
takes the centre of each object's top face (the middle of the extent of its highest points) and, for the
nearest object within reach of the pinch point, moves the end effector towards that centre horizontally and,
where the pinch point is above the grasp height (``grasp_depth`` under the top face), down to it, a bounded
step at a time, looking again after each step. The closing goes on when the offset is within tolerance,
when no object is within reach, or when the correction has used its steps. A correction once
begun is finished whatever the policy commands meanwhile (a diffusion policy's chunk moves on while the arm
is held back, and may no longer close): after its moves the gripper closes with the arm held for a few
steps, then the policy's actions pass again. The policy's own action passes through unchanged whenever it
does not close the gripper.

``GraspCorrected`` composes a policy and the correction into one TorchRL policy; ``env_transform()`` gives
what its env needs (the policy's primer, the correction's state, the wrist camera).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase, TensorDictSequential
from torchrl.data import Unbounded
from torchrl.envs import Compose, TensorDictPrimer

from worlddp.envs import get_task, keys
from worlddp.envs.simulator import TRANSLATION_PER_UNIT
from worlddp.envs.wrist import WristCamera, back_project
from worlddp.policy.flat import flat_reader, write_flat

ACTION = "action"
GRIPPER = 4  # the action's gripper entry: +1 closes, -1 opens (a change of the closure)

IDLE, CORRECTING, CLOSING, RELEASED = 0, 1, 2, 3
PHASE = ("gc", "phase")  # (1,): IDLE; CORRECTING (holding the closing back: looking, moving); CLOSING (closing
#                          in place after the correction); RELEASED (the policy's closing goes on as it commands)
STEPS = ("gc", "steps")  # (1,): env steps of the current phase (CORRECTING: looks and moves; CLOSING: closes)
CORRECTED = ("gc", "corrected")  # (1,): this step's action is a corrective move
OFFSET = ("gc", "offset")  # (3,): at a step that read a wrist view, the estimated move to the grasp point: the
#                           object's top-face centre - the pinch point (x, y), and the descent to the grasp height (z)
NOTHING_IN_REACH = ("gc", "nothing_in_reach")  # (1,): this step read a wrist view and found no cube within reach


@dataclass
class GraspCorrectionConfig:
    """Parameters of the grasp correction (metres, env steps; ``grasp`` in conf/evaluate.yaml)."""

    close_above: float = 0.2  # a gripper action above this closes ...
    open_below: float = 0.5  # ... a gripper whose closure (0 open .. 1 closed) is below this: a grasp starts
    reach: float = 0.03  # objects whose top-face centre is this far from the pinch point, horizontally, or nearer
    below: float = 0.06  # and whose top face is at most this far below the pinch point ...
    above: float = 0.04  # ... or this far above it, are within reach
    top_band: float = 0.008  # an object's top face: its points within this of its highest one
    tolerance: float = 0.003  # horizontal offsets this small are not corrected
    grasp_depth: float = 0.02  # the grasp height: this far under the top face (half an OGBench cube's 4 cm edge)
    height_tolerance: float = 0.01  # a pinch point this far above the grasp height, or less, is not lowered
    gain: float = 2.0  # a corrective step commands gain x the offset: OGBench's controller covers about a third
    #                    of a commanded move in one step, so gain 1 would creep
    max_step: float = 0.015  # the largest move one corrective step commands, horizontally and vertically each
    max_steps: int = 10  # env steps (looks and moves) a correction may take before the closing goes on: a
    #                      descent covers about 7 mm a step (tests/test_grasp.py), the reach window 6 cm
    close_steps: int = 3  # after a correction, env steps the gripper closes with the arm held, whatever the
    #                       policy commands (its own actions moved on while it was held back)

    def __post_init__(self):
        if not 0 < self.tolerance < self.reach:
            raise ValueError(f"grasp correction: tolerance={self.tolerance} must be in (0, reach={self.reach})")
        if self.height_tolerance <= 0 or self.grasp_depth < 0:
            raise ValueError(
                f"grasp correction: height_tolerance={self.height_tolerance} must be > 0 and "
                f"grasp_depth={self.grasp_depth} >= 0"
            )
        if self.max_step <= 0 or self.max_steps < 2:
            raise ValueError(
                f"grasp correction: max_step={self.max_step} must be > 0 and max_steps={self.max_steps} >= 2 "
                "(one look, then moves)"
            )


def graspable_entities(task: str) -> list[int]:
    """Entity ids (2 + object index) of the task's cubes: the objects a grasp correction aligns to."""
    return [2 + i for i, name in enumerate(get_task(task).objects) if name.startswith("cube")]


def object_offset(
    depth: torch.Tensor,
    labels: torch.Tensor,
    camera_pos: torch.Tensor,
    camera_rot: torch.Tensor,
    pinch: torch.Tensor,
    graspable: list[int],
    cfg: GraspCorrectionConfig,
) -> torch.Tensor | None:
    """The move (3,) from the pinch point (3,) to the grasp point of the nearest graspable object within reach
    in one wrist view (depth, labels (S, S); camera pose (3,), (3, 3)): to its top-face centre horizontally,
    and down to ``grasp_depth`` under its top face (0 where the pinch point is not above that); None if no
    object is within reach."""
    points = back_project(depth, camera_pos, camera_rot)  # (S, S, 3)
    best = None
    for entity in graspable:
        seen = points[labels == entity]  # (P, 3)
        if len(seen) == 0:
            continue
        top = seen[seen[:, 2] >= seen[:, 2].max() - cfg.top_band]  # (P', 3): its top face
        centre = (top[:, :2].amin(0) + top[:, :2].amax(0)) / 2  # the middle of its extent: pixels sample an
        offset = centre - pinch[:2]  # obliquely seen face unevenly, so their mean leans towards the camera
        height = top[:, 2].mean() - pinch[2]
        if offset.norm() <= cfg.reach and -cfg.below <= height <= cfg.above:
            if best is None or offset.norm() < best[:2].norm():
                best = torch.cat([offset, (height - cfg.grasp_depth).clamp(max=0.0).reshape(1)])
    return best


class RowStep(NamedTuple):
    """What one step of the correction does in one row: the action to execute, whether to ask for a wrist
    view, whether the action is a corrective move, the next phase and its step count, the offset a view gave
    (None: no view read, or no cube in reach) and whether a view read found no cube in reach."""

    action: torch.Tensor
    request: bool = False
    corrected: bool = False
    phase: int = IDLE
    steps: int = 0
    offset: torch.Tensor | None = None
    nothing_in_reach: bool = False


class GraspCorrection(TensorDictModuleBase):
    """Corrects the end effector's position before a grasp closes (module docstring).

    Args:
        graspable: entity ids of the objects to align to (``graspable_entities(task)``).
        cfg: thresholds and bounds.
    Reads the policy's ``action``, ``gripper_state``, ``ee_pos`` and the wrist view; writes ``action``
    (corrected), ``WRIST_REQUEST`` and its state (``PHASE``, ``STEPS``), ``CORRECTED``, ``OFFSET`` and
    ``NOTHING_IN_REACH``.
    """

    def __init__(self, graspable: list[int], cfg: GraspCorrectionConfig | None = None):
        super().__init__()
        if not graspable:
            raise ValueError("grasp correction: the task has no graspable objects (cubes)")
        self.graspable, self.cfg = list(graspable), cfg or GraspCorrectionConfig()
        self.in_keys = [
            ACTION,
            keys.GRIPPER_STATE,
            keys.EE_POS,
            keys.WRIST_DEPTH,
            keys.WRIST_LABELS,
            keys.WRIST_CAMERA_POS,
            keys.WRIST_CAMERA_ROT,
            keys.WRIST_SEEN,
            PHASE,
            STEPS,
        ]
        self.out_keys = [ACTION, keys.WRIST_REQUEST, PHASE, STEPS, CORRECTED, OFFSET, NOTHING_IN_REACH]

    def env_transform(self) -> Compose:
        """Its state (zeros at reset) and the wrist camera, for ``env.append_transform``."""
        long = {"dtype": torch.long}
        specs = {
            PHASE: Unbounded((1,), **long),
            STEPS: Unbounded((1,), **long),
            keys.WRIST_REQUEST: Unbounded((1,), dtype=torch.bool),
        }
        return Compose(TensorDictPrimer(specs, default_value=0, expand_specs=True), WristCamera())

    def _move(self, offset: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
        """The corrective action (5,): a move along ``offset`` (3,) of at most ``max_step`` horizontally and
        vertically each, yaw and gripper held."""
        wanted = self.cfg.gain * offset
        horizontal = wanted[:2] * min(1.0, self.cfg.max_step / max(float(wanted[:2].norm()), 1e-12))
        action = torch.zeros_like(like)
        action[:2] = horizontal / TRANSLATION_PER_UNIT
        action[2] = wanted[2].clamp(min=-self.cfg.max_step) / TRANSLATION_PER_UNIT
        return action

    def _aligned(self, offset: torch.Tensor) -> bool:
        return float(offset[:2].norm()) <= self.cfg.tolerance and float(-offset[2]) <= self.cfg.height_tolerance

    def _step(self, action, closing, phase, steps, view) -> RowStep:
        """One row's step of the correction's state machine."""
        cfg = self.cfg
        if phase == CLOSING:  # after a correction: close in place, whatever the policy commands meanwhile
            if steps < cfg.close_steps:
                return RowStep(self._close(action), phase=CLOSING, steps=steps + 1)
            phase, steps = RELEASED, 0
        if phase == CORRECTING:  # the policy began a grasp: it is finished whatever the policy commands meanwhile
            return self._correct(action, steps, view)
        if not closing:
            return RowStep(action, phase=IDLE, steps=0)
        if phase == RELEASED:
            return RowStep(action, phase=RELEASED, steps=steps)
        return RowStep(torch.zeros_like(action), request=True, phase=CORRECTING, steps=1)  # a grasp begins: look

    def _correct(self, action, steps, view) -> RowStep:
        """A step of a correction under way: move towards the object seen, or close."""
        cfg = self.cfg
        offset = None if view is None else object_offset(*view, self.graspable, cfg)
        nothing = offset is None and view is not None
        done = offset is None or self._aligned(offset)  # nothing to align to, or aligned
        if done and steps == 1:  # at the first look, nothing moved: the policy's closing goes on
            return RowStep(action, phase=RELEASED, steps=0, offset=offset, nothing_in_reach=nothing)
        if done or steps >= cfg.max_steps:  # after moves: close in place, whatever the policy commands now
            return RowStep(self._close(action), phase=CLOSING, steps=1, offset=offset, nothing_in_reach=nothing)
        return RowStep(
            self._move(offset, action), request=True, corrected=True, phase=CORRECTING, steps=steps + 1, offset=offset
        )

    @staticmethod
    def _close(like: torch.Tensor) -> torch.Tensor:
        """The action (5,) that closes the gripper with the arm held."""
        held = torch.zeros_like(like)
        held[GRIPPER] = 1.0
        return held

    @torch.no_grad()
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        flat = flat_reader(tensordict)
        action, phase, steps = flat(ACTION).clone(), flat(PHASE).clone(), flat(STEPS).clone()
        closing = (action[:, GRIPPER] > self.cfg.close_above) & (flat(keys.GRIPPER_STATE)[:, 0] < self.cfg.open_below)
        seen = flat(keys.WRIST_SEEN)[:, 0]
        views = [flat(k) for k in (keys.WRIST_DEPTH, keys.WRIST_LABELS, keys.WRIST_CAMERA_POS, keys.WRIST_CAMERA_ROT)]
        pinch = flat(keys.EE_POS)
        request = torch.zeros(len(action), 1, dtype=torch.bool, device=action.device)
        corrected, nothing = torch.zeros_like(request), torch.zeros_like(request)
        offsets = torch.zeros(len(action), 3, device=action.device)
        for row in range(len(action)):
            view = (*(v[row] for v in views), pinch[row]) if seen[row] else None
            out = self._step(action[row], bool(closing[row]), int(phase[row]), int(steps[row]), view)
            action[row], request[row], corrected[row] = out.action, out.request, out.corrected
            phase[row], steps[row], nothing[row] = out.phase, out.steps, out.nothing_in_reach
            if out.offset is not None:
                offsets[row] = out.offset
        write_flat(
            tensordict,
            {
                ACTION: action,
                keys.WRIST_REQUEST: request,
                PHASE: phase,
                STEPS: steps,
                CORRECTED: corrected,
                OFFSET: offsets,
                NOTHING_IN_REACH: nothing,
            },
        )
        return tensordict


class GraspCorrected(TensorDictSequential):
    """A policy followed by the grasp correction: one TorchRL policy (``env.rollout``, collectors)."""

    def __init__(self, policy: TensorDictModuleBase, correction: GraspCorrection):
        super().__init__(policy, correction)
        self.policy, self.correction = policy, correction

    def env_transform(self) -> Compose:
        """The wrapped policy's primer, then the correction's state and wrist camera."""
        return Compose(self.policy.primer(), self.correction.env_transform())
