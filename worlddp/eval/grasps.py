"""Per-episode grasp diagnostics, from the executed actions and the privileged state of any method:

* a grasp **attempt** starts at each step whose executed action starts closing an open gripper (the grasp
  correction's thresholds: gripper action above ``close_above`` while the closure is below ``open_below``);
* it **held** when, before the next attempt and within ``HOLD_WINDOW`` steps, a cube the gripper touches
  is at least ``LIFT`` above its height at the attempt (it was lifted, not pushed);
* where each attempt closes: the pinch point's horizontal distance to the nearest cube's centre and its height
  above that centre (an attempt **near** a cube is within ``NEAR`` horizontally; near but more than ``HIGH``
  above the centre, the fingers close over the cube's top);
* **corrections**: the grasp correction's corrective moves (``("gc", "corrected")``), counted as runs of
  consecutive steps, and in steps; and its looks that found no cube within reach (the closing went on
  where no cube was to be grasped).

``correction_picture`` shows an episode's first correction through the main and the wrist camera.
"""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDictBase

from worlddp.envs import SimState, get_task, keys
from worlddp.figures import ENTITY_PALETTE, depth_image, panel_sheet
from worlddp.policy.grasp import CORRECTED, GRIPPER, NOTHING_IN_REACH, OFFSET, GraspCorrectionConfig

LIFT = 0.02  # metres above the cube's height at the attempt
HOLD_WINDOW = 40  # env steps after an attempt in which the lift must happen
NEAR = GraspCorrectionConfig.reach  # metres: an attempt this near a cube's centre horizontally is near it
HIGH = GraspCorrectionConfig.height_tolerance  # metres: a near attempt whose pinch point is this far above the
#                                                cube's centre (its grasp height), or more, closes high


def _rising(flags: torch.Tensor) -> torch.Tensor:
    """(T,) bool -> the steps where ``flags`` turns true."""
    before = torch.cat([flags.new_zeros(1), flags[:-1]])
    return (flags & ~before).nonzero().squeeze(-1)


def attempt_steps(episode: TensorDictBase, cfg: GraspCorrectionConfig | None = None) -> torch.Tensor:
    """(A,) the steps of one episode (T steps) where a grasp attempt starts."""
    cfg = cfg or GraspCorrectionConfig()
    closing = (episode.get("action")[:, GRIPPER] > cfg.close_above) & (
        episode.get(keys.GRIPPER_STATE)[:, 0] < cfg.open_below
    )  # (T,)
    return _rising(closing)


def grasp_diagnostics(episode: TensorDictBase, task: str, cfg: GraspCorrectionConfig | None = None) -> dict:
    """Grasp attempts, held grasps and grasp corrections of one episode (T steps)."""
    attempts, steps = attempt_steps(episode, cfg), episode.shape[0]
    cubes = [i for i, name in enumerate(get_task(task).objects) if name.startswith("cube")]
    height = episode.get(("next", *keys.CUBE_POS))[..., 2]  # (T, C)
    touching = episode.get(("next", keys.CONTACT))[:, cubes]  # (T, C)
    held = 0
    for k, start in enumerate(attempts.tolist()):
        end = min(steps, start + HOLD_WINDOW, *attempts[k + 1 : k + 2].tolist())
        lifted = (height[start:end] - height[start]) >= LIFT
        held += bool((lifted & touching[start:end]).any())
    corrected = episode.get(CORRECTED, None)
    corrected = torch.zeros(steps, dtype=torch.bool) if corrected is None else corrected[:, 0].bool()
    nothing = episode.get(NOTHING_IN_REACH, None)
    return {
        "grasp_attempts": len(attempts),
        "grasp_attempt_offsets": attempt_offsets(episode, attempts, cubes),
        "grasps_held": held,
        "grasp_corrections": len(_rising(corrected)),
        "grasp_correction_steps": int(corrected.sum()),
        "grasp_looks_nothing_in_reach": 0 if nothing is None else int(nothing.sum()),
    }


def attempt_offsets(episode: TensorDictBase, attempts: torch.Tensor, cubes: list[int]) -> list[list[float]]:
    """Per attempt, [horizontal distance, height above] of the pinch point to the horizontally nearest cube's
    centre (metres), from the observation the closing action was chosen on."""
    if not cubes:
        return []
    pinch, cube = episode.get(keys.EE_POS)[attempts], episode.get(keys.CUBE_POS)[attempts]  # (A, 3), (A, C, 3)
    distance, nearest = (cube[..., :2] - pinch[:, None, :2]).norm(dim=-1).min(-1)  # (A,), (A,)
    height = pinch[:, 2] - cube[torch.arange(len(attempts)), nearest, 2]
    return torch.stack([distance, height], -1).tolist()


def summarise_grasps(records: list[dict]) -> dict:
    """Totals over episodes, the held fraction of attempts and the episodes with a held grasp."""
    attempts = sum(r["grasp_attempts"] for r in records)
    held = sum(r["grasps_held"] for r in records)
    near = [height for r in records for horizontal, height in r["grasp_attempt_offsets"] if horizontal <= NEAR]
    return {
        "grasp_attempts": attempts,
        "grasp_attempts_near": len(near),
        "grasp_attempts_near_high": sum(height >= HIGH for height in near),
        "grasps_held": held,
        "grasp_hold_rate": held / attempts if attempts else None,
        "episodes_with_held_grasp": sum(r["grasps_held"] > 0 for r in records) / max(1, len(records)),
        "grasp_corrections": sum(r["grasp_corrections"] for r in records),
        "grasp_correction_steps": sum(r["grasp_correction_steps"] for r in records),
        "grasp_looks_nothing_in_reach": sum(r["grasp_looks_nothing_in_reach"] for r in records),
    }


CORRECTION_KEYS = [  # what the picture of a correction needs of an episode
    keys.EPISODE_INDEX,
    CORRECTED,
    OFFSET,
    ("next", keys.WRIST_DEPTH),
    ("next", keys.WRIST_LABELS),
    ("next", keys.QPOS),
    ("next", keys.QVEL),
    ("next", keys.BUTTON_STATES),  # scene tasks
]


def correction_steps(episode: TensorDictBase) -> tuple[int, int] | None:
    """(first, last) step of the episode's first run of corrective moves, or None if it has none."""
    corrected = episode.get(CORRECTED, None)
    if corrected is None or not corrected.any():
        return None
    flags = corrected[:, 0].bool()
    first = int(flags.nonzero()[0])
    after = (~flags[first:]).nonzero()
    last = first + (int(after[0]) - 1 if len(after) else len(flags) - first - 1)
    return first, last


def correction_picture(episode: TensorDictBase, task: str, image_size: int = 224, close_steps: int = 3):
    """The first correction of an episode: the main camera and the wrist camera (depth, entity ids) before it
    and after it, and the main camera once the gripper closed; None if the episode corrected nothing."""
    steps = correction_steps(episode)
    if steps is None:
        return None
    first, last = steps
    sim = get_task(task).make_simulator(image_size, "faithful")

    def main_camera(step: TensorDictBase) -> np.ndarray:
        buttons = step.get(keys.BUTTON_STATES, None)
        qpos, qvel = step[keys.QPOS].double().numpy(), step[keys.QVEL].double().numpy()
        sim.set_state(SimState(qpos, qvel, None if buttons is None else buttons.numpy()))
        return sim.render()

    closed = min(len(episode) - 1, last + 1 + close_steps)
    before = episode[first - 1]["next"] if first > 0 else episode[first]  # the view the first move was read from
    after = episode[last]["next"]  # the view read after the last move
    rows = [
        [
            (main_camera(before), f"main camera, step {first}"),
            (main_camera(after), f"after {last - first + 1} moves"),
            (main_camera(episode[closed]["next"]), "gripper closed"),
        ],
        [
            (depth_image(before[keys.WRIST_DEPTH].numpy()), "wrist depth, before"),
            (depth_image(after[keys.WRIST_DEPTH].numpy()), "wrist depth, after"),
            (None, ""),
        ],
        [
            (ENTITY_PALETTE[before[keys.WRIST_LABELS].numpy()].astype(np.uint8), "wrist entity ids, before"),
            (ENTITY_PALETTE[after[keys.WRIST_LABELS].numpy()].astype(np.uint8), "wrist entity ids, after"),
            (None, ""),
        ],
    ]
    sim.close()
    offset = episode[first][OFFSET] * 1000
    index = episode.get(keys.EPISODE_INDEX, None)
    where = f"episode {int(index[0])}, " if index is not None else ""
    title = (
        f"{task}: grasp correction, {where}estimated offset ({offset[0]:.1f}, {offset[1]:.1f}) mm, descent "
        f"{-offset[2]:.1f} mm at step {first}"
    )
    return panel_sheet(title, rows)
