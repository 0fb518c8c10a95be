"""Success criteria, judged on privileged object state at the step where they are asked.

Two criteria are reported side by side:

* the paper's (WorldDP appendix): every cube within 12 cm of its target; in the scene, both button
  states equal to the goal's, the drawer handle within 4 cm and the window handle within 3 cm (the
  scene's cube is not scored);
* OGBench's own (``_compute_successes``): every cube within 4 cm; in the scene also the cube within
  4 cm, buttons equal, drawer and window within 4 cm.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from worlddp.envs.state import ObjectState

PAPER_CUBE_TOLERANCE = 0.12
OGBENCH_CUBE_TOLERANCE = 0.04
DRAWER_TOLERANCE = 0.04
PAPER_WINDOW_TOLERANCE = 0.03
OGBENCH_WINDOW_TOLERANCE = 0.04


@dataclass(frozen=True)
class Success:
    """The outcome of both criteria plus the partial progress each task family reports.

    ``cubes_placed`` counts cubes within the paper's tolerance (cube tasks; 0 for the scene);
    ``buttons_match`` is whether every button is in its goal state (scene; True for cube tasks).
    """

    success: bool
    success_ogbench: bool
    cubes_placed: int
    buttons_match: bool


def _cube_distances(state: ObjectState, goal: ObjectState) -> np.ndarray:
    return np.linalg.norm(np.asarray(state.cube_pos) - np.asarray(goal.cube_pos), axis=-1)


def cube_success(state: ObjectState, goal: ObjectState) -> Success:
    """Cube-Single / Cube-Triple: every cube within 12 cm (paper) or 4 cm (OGBench) of its target."""
    dist = _cube_distances(state, goal)
    placed = int((dist <= PAPER_CUBE_TOLERANCE).sum())
    return Success(
        success=placed == len(dist),
        success_ogbench=bool((dist <= OGBENCH_CUBE_TOLERANCE).all()),
        cubes_placed=placed,
        buttons_match=True,
    )


def scene_success(state: ObjectState, goal: ObjectState) -> Success:
    """Scene-Single-Direct / -Composite: buttons, drawer and window against the goal state."""
    if not (state.is_scene and goal.is_scene):
        raise ValueError("scene_success needs scene object states (with button_states, drawer_pos, window_pos)")
    buttons = bool(np.array_equal(np.asarray(state.button_states), np.asarray(goal.button_states)))
    drawer_err = abs(float(state.drawer_pos) - float(goal.drawer_pos))
    window_err = abs(float(state.window_pos) - float(goal.window_pos))
    cube_ok = bool((_cube_distances(state, goal) <= OGBENCH_CUBE_TOLERANCE).all())
    return Success(
        success=buttons and drawer_err <= DRAWER_TOLERANCE and window_err <= PAPER_WINDOW_TOLERANCE,
        success_ogbench=cube_ok
        and buttons
        and drawer_err <= DRAWER_TOLERANCE
        and window_err <= OGBENCH_WINDOW_TOLERANCE,
        cubes_placed=0,
        buttons_match=buttons,
    )
