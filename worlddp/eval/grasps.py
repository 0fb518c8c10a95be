"""Per-episode grasp diagnostics, from the executed actions and the privileged state of any method:

* a grasp **attempt** starts at each step whose executed action starts closing an open gripper (the grasp
  correction's thresholds: gripper action above ``close_above`` while the closure is below ``open_below``);
* it **held** when, before the next attempt and within ``HOLD_WINDOW`` steps, a cube the gripper touches
  is at least ``LIFT`` above its height at the attempt (it was lifted, not pushed);
* **corrections**: the grasp correction's corrective moves (``("gc", "corrected")``), counted as runs of
  consecutive steps, and in steps.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase

from worlddp.envs import get_task, keys
from worlddp.policy.grasp import CORRECTED, GRIPPER, GraspCorrectionConfig

LIFT = 0.02  # metres above the cube's height at the attempt
HOLD_WINDOW = 40  # env steps after an attempt in which the lift must happen


def _rising(flags: torch.Tensor) -> torch.Tensor:
    """(T,) bool -> the steps where ``flags`` turns true."""
    before = torch.cat([flags.new_zeros(1), flags[:-1]])
    return (flags & ~before).nonzero().squeeze(-1)


def grasp_diagnostics(episode: TensorDictBase, task: str, cfg: GraspCorrectionConfig | None = None) -> dict:
    """Grasp attempts, held grasps and grasp corrections of one episode (T steps)."""
    cfg = cfg or GraspCorrectionConfig()
    closing = (episode.get("action")[:, GRIPPER] > cfg.close_above) & (
        episode.get(keys.GRIPPER_STATE)[:, 0] < cfg.open_below
    )  # (T,)
    attempts = _rising(closing)
    cubes = [i for i, name in enumerate(get_task(task).objects) if name.startswith("cube")]
    height = episode.get(("next", *keys.CUBE_POS))[..., 2]  # (T, C)
    touching = episode.get(("next", keys.CONTACT))[:, cubes]  # (T, C)
    held = 0
    for k, start in enumerate(attempts.tolist()):
        end = min(len(closing), start + HOLD_WINDOW, *attempts[k + 1 : k + 2].tolist())
        lifted = (height[start:end] - height[start]) >= LIFT
        held += bool((lifted & touching[start:end]).any())
    corrected = episode.get(CORRECTED, None)
    corrected = torch.zeros_like(closing) if corrected is None else corrected[:, 0].bool()
    return {
        "grasp_attempts": len(attempts),
        "grasps_held": held,
        "grasp_corrections": len(_rising(corrected)),
        "grasp_correction_steps": int(corrected.sum()),
    }


def summarise_grasps(records: list[dict]) -> dict:
    """Totals over episodes, the held fraction of attempts and the episodes with a held grasp."""
    attempts = sum(r["grasp_attempts"] for r in records)
    held = sum(r["grasps_held"] for r in records)
    return {
        "grasp_attempts": attempts,
        "grasps_held": held,
        "grasp_hold_rate": held / attempts if attempts else None,
        "episodes_with_held_grasp": sum(r["grasps_held"] > 0 for r in records) / max(1, len(records)),
        "grasp_corrections": sum(r["grasp_corrections"] for r in records),
        "grasp_correction_steps": sum(r["grasp_correction_steps"] for r in records),
    }
