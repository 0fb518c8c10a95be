"""The wrist camera: a small camera fixed to the gripper, looking down past the fingers at the pinch point
(the paper's end-effector-mounted depth camera, "Hierarchical Execution"). worlddp adds it to OGBench's
MJCF model before compilation; OGBench's own files are not edited.

Pose, in the frame of the gripper body ``ur5e/robotiq/base`` (its z axis points from the flange through
the fingers): 5 cm to the side of the fingers' plane (body x) and 6 cm along z, its optical axis aimed at
the pinch point (0, 0, 14.5 cm). Field of view 60 degrees (vertical), square images of ``WRIST_SIZE``
pixels: focal length ``f = (size / 2) / tan(30 deg)`` pixels, principal point at the image centre.

``WristCamera`` is the env side: a TorchRL transform that renders the view into the next observation
only at the steps whose input asks for it (``WRIST_REQUEST``, raised by the grasp correction), so an
episode that never asks renders nothing. ``back_project`` turns a view into world points.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.data import Bounded, Composite, Unbounded
from torchrl.envs import Transform

from worlddp.envs import keys

WRIST_BODY = "ur5e/robotiq/base"  # the gripper body (the gripper's MJCF is attached as ur5e/robotiq/)
WRIST_CAMERA = "ur5e/robotiq/wrist"  # the camera's name in the compiled model
WRIST_POSITION = (0.05, 0.0, 0.06)  # metres, in the gripper body's frame
PINCH_POINT = (0.0, 0.0, 0.145)  # the pinch site, in the same frame
WRIST_FOVY = 60.0  # degrees
WRIST_SIZE = 32  # pixels


def wrist_axes() -> tuple[float, ...]:
    """MuJoCo ``xyaxes`` of the camera: image x along the body's y, the optical axis (camera -z) at the
    pinch point."""
    view = np.subtract(PINCH_POINT, WRIST_POSITION)
    z = -view / np.linalg.norm(view)  # a MuJoCo camera looks along its -z
    x = np.array([0.0, 1.0, 0.0])
    y = np.cross(z, x)
    return (*x, *y)


def add_wrist_camera(mjcf_model) -> None:
    """Add the wrist camera to an OGBench manipulation scene's MJCF root (before it is compiled)."""
    gripper = mjcf_model.find("body", WRIST_BODY)
    if gripper is None:
        raise ValueError(f"the OGBench model has no gripper body {WRIST_BODY} to carry the wrist camera")
    gripper.add(
        "camera",
        name=WRIST_CAMERA.rsplit("/", 1)[1],
        mode="fixed",
        pos=WRIST_POSITION,
        xyaxes=wrist_axes(),
        fovy=WRIST_FOVY,
    )


def focal_length(size: int = WRIST_SIZE) -> float:
    """The wrist camera's focal length in pixels for ``size`` x ``size`` images."""
    return (size / 2) / math.tan(math.radians(WRIST_FOVY / 2))


def back_project(depth: torch.Tensor, camera_pos: torch.Tensor, camera_rot: torch.Tensor) -> torch.Tensor:
    """World points (..., S, S, 3) of a wrist view: depth (..., S, S) in metres along the optical axis, the
    camera's world position (..., 3) and rotation (..., 3, 3) (``Simulator.wrist_pose``). Row 0 is the
    image's top, as rendered."""
    size = depth.shape[-1]
    f = focal_length(size)
    pixel = torch.arange(size, dtype=depth.dtype, device=depth.device) + 0.5 - size / 2  # (S,) from the centre
    x = pixel[None, :] * depth / f  # (..., S, S): image right
    y = -pixel[:, None] * depth / f  # image up (rows run down)
    camera_frame = torch.stack([x, y, -depth], dim=-1)  # (..., S, S, 3): the camera looks along its -z
    return camera_pos[..., None, None, :] + torch.einsum("...ij,...uvj->...uvi", camera_rot, camera_frame)


class WristCamera(Transform):
    """Renders the wrist camera into the next observation at the steps whose input tensordict holds a true
    ``WRIST_REQUEST``; the other steps (and resets) observe zeros with ``WRIST_SEEN`` false. Keys (S =
    ``WRIST_SIZE``): ``WRIST_DEPTH`` (S, S) float32 metres, ``WRIST_LABELS`` (S, S) uint8 entity ids,
    ``WRIST_CAMERA_POS`` (3,) and ``WRIST_CAMERA_ROT`` (3, 3) from the forward kinematics, ``WRIST_SEEN`` (1,)."""

    def __init__(self):
        super().__init__(in_keys=[], out_keys=list(WRIST_SHAPES))

    def _simulator(self):
        return self.parent.base_env._env.sim  # GymWrapper's gymnasium env: an OGBenchTask

    def _view(self, render: bool, like: TensorDictBase) -> dict:
        view = {key: torch.zeros(shape, dtype=dtype) for key, (shape, dtype) in WRIST_SHAPES.items()}
        if render:
            sim = self._simulator()
            depth, labels = sim.render_wrist()
            position, rotation = sim.wrist_pose()
            view |= {
                keys.WRIST_DEPTH: torch.from_numpy(depth),
                keys.WRIST_LABELS: torch.from_numpy(labels),
                keys.WRIST_CAMERA_POS: torch.from_numpy(position).float(),
                keys.WRIST_CAMERA_ROT: torch.from_numpy(rotation).float(),
                keys.WRIST_SEEN: torch.ones(1, dtype=torch.bool),
            }
        return {key: value.to(like.device) for key, value in view.items()}

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        request = tensordict.get(keys.WRIST_REQUEST, None)
        if next_tensordict.batch_size != torch.Size([]):
            raise ValueError("WristCamera renders one simulator: append it to an unbatched task env (make_env)")
        render = request is not None and bool(request.any())
        next_tensordict.update(self._view(render, next_tensordict))
        return next_tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        tensordict_reset.update(self._view(False, tensordict_reset))
        return tensordict_reset

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        device = observation_spec.device
        for key, (shape, dtype) in WRIST_SHAPES.items():
            if dtype == torch.bool:
                observation_spec[key] = Bounded(0, 1, shape, dtype=dtype, device=device)
            else:
                observation_spec[key] = Unbounded(shape, dtype=dtype, device=device)
        return observation_spec


WRIST_SHAPES = {  # the wrist observation's keys, shapes and dtypes
    keys.WRIST_DEPTH: ((WRIST_SIZE, WRIST_SIZE), torch.float32),
    keys.WRIST_LABELS: ((WRIST_SIZE, WRIST_SIZE), torch.uint8),
    keys.WRIST_CAMERA_POS: ((3,), torch.float32),
    keys.WRIST_CAMERA_ROT: ((3, 3), torch.float32),
    keys.WRIST_SEEN: ((1,), torch.bool),
}
