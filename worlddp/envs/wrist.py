"""The wrist camera: a small camera fixed to the gripper, looking down past the fingers at the pinch point
(the paper's end-effector-mounted depth camera, "Hierarchical Execution"). worlddp adds it to OGBench's
MJCF model before compilation; OGBench's own files are not edited.

Pose, in the frame of the gripper body ``ur5e/robotiq/base`` (its z axis points from the flange through
the fingers): 5 cm to the side of the fingers' plane (body x) and 6 cm along z, its optical axis aimed at
the pinch point (0, 0, 14.5 cm). Field of view 60 degrees (vertical), square images of ``WRIST_SIZE``
pixels: focal length ``f = (size / 2) / tan(30 deg)`` pixels, principal point at the image centre.
"""

from __future__ import annotations

import math

import numpy as np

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
