"""Entity features: one row per entity, in the task's slot order, read from the simulator state.

The entity-state track (``worlddp.data.entity_states``) replaces the OCE's slots by these rows, normalised
with statistics of the play data. Every row has ``ENTITY_WIDTH`` columns, zero-padded:

==========  ==========================================================================================
entity      columns
==========  ==========================================================================================
robot       end-effector x, y, z (m), sin yaw, cos yaw, gripper closure (0 open .. 1 closed), velocity x, y, z (m/s)
background  zeros (nothing of it moves)
cube        x, y, z (m), sin 4 yaw, cos 4 yaw (a cube looks the same every quarter turn)
button      state (0 / 1)
drawer      slide position (m; closed 0, open -0.16)
window      slide position (m; closed 0, open 0.2)
==========  ==========================================================================================
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import torch

from worlddp.envs.tasks import BACKGROUND, ROBOT, TaskSpec

ENTITY_WIDTH = 9
CUBE_SYMMETRY = 4  # quarter turns that leave a cube unchanged


REACH_SITES = {"button": "btntop_{}", "drawer": "drawer_handle_center", "window": "window_handle_center"}
SLIDE_JOINTS = {"drawer": "drawer_slide", "window": "window_slide"}


def slide_objects(objects) -> list[int]:
    """The indices of the sliding objects (``SLIDE_JOINTS``: drawer, window) among a task's ``objects``."""
    return [i for i, name in enumerate(objects) if name in SLIDE_JOINTS]


@dataclass(frozen=True)
class Anchor:
    """Where the gripper acts on a scene object, in metres: ``point`` with the object at rest, moving by
    ``axis`` per metre of the object's slide (zeros for a button)."""

    point: tuple[float, float, float]
    axis: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class EntityLayout:
    """Where each entity's features come from in one task: the qpos address of each cube's free joint; and,
    per object, where the gripper acts on it (``anchors``: None for a cube, whose position is its feature)."""

    entities: tuple[str, ...]
    cube_qpos: tuple[int, ...]
    anchors: tuple[Anchor | None, ...] = ()

    @classmethod
    def of(cls, spec: TaskSpec, simulator) -> EntityLayout:
        model = simulator.model
        cubes = tuple(int(model.joint(f"object_joint_{i}").qposadr[0]) for i in range(simulator.num_cubes))
        return cls(spec.entities, cubes, scene_anchors(model, spec.entities[2:]))

    def reach_points(self, raw: torch.Tensor) -> torch.Tensor:
        """(..., E, ENTITY_WIDTH) raw features -> (..., O, 3): where the gripper acts on each object now (a
        cube's centre; a button's top; a drawer's or window's handle)."""
        objects = raw[..., 2:, :]  # (..., O, ENTITY_WIDTH)
        if len(self.anchors) != objects.shape[-2]:
            raise ValueError(
                f"this layout has {len(self.anchors)} anchors for {objects.shape[-2]} objects: build it with "
                "EntityLayout.of(spec, simulator)"
            )
        points = objects[..., :3].clone()  # cubes: their position columns
        for i, anchor in enumerate(self.anchors):
            if anchor is not None:
                point, axis = (torch.tensor(v, dtype=raw.dtype, device=raw.device) for v in (anchor.point, anchor.axis))
                points[..., i, :] = point + axis * objects[..., i, :1]  # a slide's first column is its position
        return points


def scene_anchors(model: mujoco.MjModel, objects: tuple[str, ...]) -> tuple[Anchor | None, ...]:
    """Each object's ``Anchor`` (None for cubes), read from the model with every joint at rest (qpos0)."""
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)  # data.qpos starts at qpos0: buttons up, drawer and window closed
    anchors = []
    for name in objects:
        kind, _, index = name.partition("_")
        if kind == "cube":
            anchors.append(None)
            continue
        point = tuple(float(v) for v in data.site(REACH_SITES[kind].format(index)).xpos)
        if kind in SLIDE_JOINTS:
            joint = model.joint(SLIDE_JOINTS[kind]).id
            anchors.append(Anchor(point, tuple(float(v) for v in data.xaxis[joint])))
        else:
            anchors.append(Anchor(point))
    return tuple(anchors)


def quaternion_yaw(wxyz: torch.Tensor) -> torch.Tensor:
    """(..., 4) unit quaternions (w, x, y, z) -> (...) yaw about the world z axis, radians."""
    w, x, y, z = wxyz.unbind(-1)
    return torch.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def _row(*columns: torch.Tensor) -> torch.Tensor:
    """Columns (..., k_i) -> (..., ENTITY_WIDTH), zero-padded."""
    row = torch.cat(columns, -1)
    return torch.nn.functional.pad(row, (0, ENTITY_WIDTH - row.shape[-1]))


def entity_features(
    layout: EntityLayout,
    ee_pos,
    ee_yaw,
    ee_vel,
    gripper_state,
    qpos,
    button_states=None,
    drawer_pos=None,
    window_pos=None,
) -> torch.Tensor:
    """(..., E, ENTITY_WIDTH) float32 features of one or many frames.

    Shapes: ``ee_pos`` / ``ee_vel`` (..., 3), ``ee_yaw`` / ``gripper_state`` / ``drawer_pos`` /
    ``window_pos`` (..., 1), ``qpos`` (..., nq), ``button_states`` (..., 2)."""
    if layout.entities[:2] != (ROBOT, BACKGROUND):
        raise ValueError(f"entities must start with {ROBOT}, {BACKGROUND}; got {layout.entities}")
    as_float = lambda value: torch.as_tensor(value).float()  # noqa: E731
    ee_pos, ee_yaw, ee_vel, gripper_state, qpos = map(as_float, (ee_pos, ee_yaw, ee_vel, gripper_state, qpos))
    robot = _row(ee_pos, ee_yaw.sin(), ee_yaw.cos(), gripper_state, ee_vel)
    rows, cube = [robot, torch.zeros_like(robot)], 0
    for name in layout.entities[2:]:
        if name.startswith("cube"):
            address = layout.cube_qpos[cube]
            position, yaw = (
                qpos[..., address : address + 3],
                quaternion_yaw(qpos[..., address + 3 : address + 7])[..., None],
            )
            rows.append(_row(position, (CUBE_SYMMETRY * yaw).sin(), (CUBE_SYMMETRY * yaw).cos()))
            cube += 1
        elif name.startswith("button"):
            rows.append(_row(as_float(button_states)[..., int(name.rsplit("_", 1)[1])][..., None]))
        elif name == "drawer":
            rows.append(_row(as_float(drawer_pos)))
        elif name == "window":
            rows.append(_row(as_float(window_pos)))
        else:
            raise ValueError(f"no entity features are defined for {name!r}")
    return torch.stack(rows, -2)


def simulator_features(layout: EntityLayout, simulator) -> torch.Tensor:
    """(E, ENTITY_WIDTH) features of the simulator's current state."""
    state, objects, proprio = simulator.get_state(), simulator.object_state(), simulator.proprio()
    scene = {}
    if simulator.is_scene:
        scene = {
            "button_states": state.button_states,
            "drawer_pos": [objects.drawer_pos],
            "window_pos": [objects.window_pos],
        }
    return entity_features(
        layout, proprio["ee_pos"], proprio["ee_yaw"], proprio["ee_vel"], proprio["gripper_state"], state.qpos, **scene
    )
