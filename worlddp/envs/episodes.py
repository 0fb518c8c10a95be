"""Evaluation episodes: a start state and a goal state, and how each task family draws them.

Goals are whole simulator states, so the goal image is rendered from the same scene with the same
look as the observations. The arm is placed at a new random pose in the goal (a goal frame from a
trajectory has the arm elsewhere too); the criteria never score the arm.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from worlddp.envs.simulator import Simulator
from worlddp.envs.state import SimState

DRAWER_CLOSED, DRAWER_OPEN = 0.0, -0.16  # drawer_slide range [-0.16, 0]
WINDOW_CLOSED, WINDOW_OPEN = 0.0, 0.2  # window_slide range [0, 0.2]
DRAWER_BUTTON, WINDOW_BUTTON = 0, 1  # button i unlocks (state 1) or locks (state 0) its mechanism
MIN_CUBE_SEPARATION = 0.07  # m between cube centres in sampled layouts (cubes are 4 cm wide)
CUBE_REST_Z = 0.02


@dataclass
class Episode:
    """One evaluation episode. ``category`` names what the goal changes (scene tasks: ``button``,
    ``drawer`` or ``window``; None for cube tasks)."""

    start: SimState
    goal: SimState
    category: str | None = None

    def to_json(self) -> dict[str, Any]:
        return {"start": self.start.to_json(), "goal": self.goal.to_json(), "category": self.category}

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> Episode:
        return cls(SimState.from_json(data["start"]), SimState.from_json(data["goal"]), data.get("category"))


def _cube_layout(sim: Simulator, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Non-overlapping cube positions (num_cubes, 3) resting on the table, and their yaws."""
    low, high = sim.object_sampling_bounds
    while True:
        xy = rng.uniform(low, high, size=(sim.num_cubes, 2))
        gaps = np.linalg.norm(xy[:, None] - xy[None], axis=-1) + np.eye(sim.num_cubes)
        if (gaps >= MIN_CUBE_SEPARATION).all():
            break
    pos = np.concatenate([xy, np.full((sim.num_cubes, 1), CUBE_REST_Z)], axis=1)
    return pos, rng.uniform(0, 2 * np.pi, size=sim.num_cubes)


def sample_cube_episode(sim: Simulator, rng: np.random.Generator) -> Episode:
    """Cube-Single / Cube-Triple: independent random layouts of every cube for start and goal."""
    start = sim.arrange(rng, *_cube_layout(sim, rng))
    goal = sim.arrange(rng, *_cube_layout(sim, rng))
    return Episode(start, goal)


def _scene_start(sim: Simulator, rng: np.random.Generator, buttons: np.ndarray) -> dict[str, Any]:
    cube_pos, cube_yaw = _cube_layout(sim, rng)
    return dict(
        cube_pos=cube_pos,
        cube_yaw=cube_yaw,
        button_states=buttons,
        drawer_pos=float(rng.uniform(DRAWER_OPEN, DRAWER_CLOSED)),
        window_pos=float(rng.uniform(WINDOW_CLOSED, WINDOW_OPEN)),
    )


def _moved(layout: dict[str, Any], category: str) -> dict[str, Any]:
    """The layout with the drawer or window slid to its far end (OGBench's open/close targets)."""
    goal = dict(layout)
    if category == "drawer":
        goal["drawer_pos"] = DRAWER_OPEN if layout["drawer_pos"] >= (DRAWER_OPEN + DRAWER_CLOSED) / 2 else DRAWER_CLOSED
    else:
        goal["window_pos"] = WINDOW_OPEN if layout["window_pos"] <= (WINDOW_OPEN + WINDOW_CLOSED) / 2 else WINDOW_CLOSED
    return goal


def _with_button(layout: dict[str, Any], button: int, state: int) -> dict[str, Any]:
    buttons = np.array(layout["button_states"], dtype=np.int64)
    buttons[button] = state
    return {**layout, "button_states": buttons}


def sample_scene_direct_episode(sim: Simulator, rng: np.random.Generator) -> Episode:
    """Scene-Single-Direct: the goal differs from the start in exactly one object: one button toggled,
    or the drawer or the window (only where its button has it unlocked) slid to its other end."""
    start = _scene_start(sim, rng, rng.integers(0, 2, size=2))
    categories = ["button"]
    if start["button_states"][DRAWER_BUTTON] == 1:
        categories.append("drawer")
    if start["button_states"][WINDOW_BUTTON] == 1:
        categories.append("window")
    category = categories[rng.integers(len(categories))]
    if category == "button":
        button = int(rng.integers(2))
        goal = _with_button(start, button, 1 - int(start["button_states"][button]))
    else:
        goal = _moved(start, category)
    return Episode(sim.arrange(rng, **start), sim.arrange(rng, **goal), category)


def sample_scene_composite_episode(sim: Simulator, rng: np.random.Generator) -> Episode:
    """Scene-Single-Composite: the goal moves the drawer or the window while it is locked at the start,
    so its button must be pressed first (the goal shows that button unlocked)."""
    category = ("drawer", "window")[rng.integers(2)]
    button = DRAWER_BUTTON if category == "drawer" else WINDOW_BUTTON
    start = _with_button(_scene_start(sim, rng, rng.integers(0, 2, size=2)), button, 0)
    goal = _with_button(_moved(start, category), button, 1)
    return Episode(sim.arrange(rng, **start), sim.arrange(rng, **goal), category)
