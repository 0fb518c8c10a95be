"""The task registry: the four OGBench tasks of the paper and everything worlddp knows about each."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from worlddp.envs import episodes
from worlddp.envs.simulator import SCENE_LIGHT_DIFFUSE, Simulator
from worlddp.envs.state import ObjectState
from worlddp.envs.success import Success, cube_success, scene_success

ROBOT, BACKGROUND = "robot", "background"


@dataclass(frozen=True)
class TaskSpec:
    """One task.

    Attributes:
        name: worlddp's name (``cube-single``, ...).
        ogbench_id: the OGBench visual env it is built on.
        objects: the manipulable entities, in slot order after robot and background.
        object_bodies: the top-level MuJoCo body of each object (its subtree is its mask).
        budget: environment steps per evaluation episode.
        success: the criteria, ``success(state, goal) -> Success`` on privileged object states.
        sample_episode: draws one (start, goal) episode, ``sample_episode(simulator, rng)``.
        light_diffuse: global light of the stable-worldmodel look (None keeps OGBench's).
        play_stack_prob: range of OGBench's per-episode probability of stacking a cube in play data.
    """

    name: str
    ogbench_id: str
    objects: tuple[str, ...]
    object_bodies: tuple[str, ...]
    budget: int
    success: Callable[[ObjectState, ObjectState], Success]
    sample_episode: Callable[[Simulator, np.random.Generator], episodes.Episode]
    light_diffuse: float | None = None
    play_stack_prob: tuple[float, float] = (0.0, 0.0)

    @property
    def entities(self) -> tuple[str, ...]:
        """Fixed entity (and slot) order: robot, background, then the objects."""
        return (ROBOT, BACKGROUND, *self.objects)

    @property
    def is_scene(self) -> bool:
        return self.success is scene_success

    def object_indices(self, names, setting: str) -> list[int]:
        """The indices among ``objects`` of ``names``, given by the option ``setting``; a name the task
        lacks is refused, naming that option and the task's objects."""
        unknown = [name for name in names if name not in self.objects]
        if unknown:
            raise ValueError(
                f"{setting}={list(names)}: {unknown} not among {self.name}'s objects {list(self.objects)}; "
                "name some of these"
            )
        return [self.objects.index(name) for name in names]

    def make_simulator(self, image_size: int = 224, look: str = "faithful", mode: str = "task") -> Simulator:
        return Simulator(self.ogbench_id, self.object_bodies, image_size, look, self.light_diffuse, mode)


_SCENE_OBJECTS = ("cube", "button_0", "button_1", "drawer", "window")
_SCENE_BODIES = ("object_0", "buttonbox_0", "buttonbox_1", "drawer_base", "window")

TASKS: dict[str, TaskSpec] = {
    spec.name: spec
    for spec in (
        TaskSpec(
            name="cube-single",
            ogbench_id="visual-cube-single-v0",
            objects=("cube",),
            object_bodies=("object_0",),
            budget=200,
            success=cube_success,
            sample_episode=episodes.sample_cube_episode,
        ),
        TaskSpec(
            name="cube-triple",
            ogbench_id="visual-cube-triple-v0",
            objects=("cube_0", "cube_1", "cube_2"),
            object_bodies=("object_0", "object_1", "object_2"),
            budget=600,
            success=cube_success,
            sample_episode=episodes.sample_cube_episode,
            play_stack_prob=(0.05, 0.35),
        ),
        TaskSpec(
            name="scene-direct",
            ogbench_id="visual-scene-v0",
            objects=_SCENE_OBJECTS,
            object_bodies=_SCENE_BODIES,
            budget=200,
            success=scene_success,
            sample_episode=episodes.sample_scene_direct_episode,
            light_diffuse=SCENE_LIGHT_DIFFUSE,
            play_stack_prob=(0.5, 0.5),
        ),
        TaskSpec(
            name="scene-composite",
            ogbench_id="visual-scene-v0",
            objects=_SCENE_OBJECTS,
            object_bodies=_SCENE_BODIES,
            budget=400,
            success=scene_success,
            sample_episode=episodes.sample_scene_composite_episode,
            light_diffuse=SCENE_LIGHT_DIFFUSE,
            play_stack_prob=(0.5, 0.5),
        ),
    )
}


def get_task(name: str, source: str = "task") -> TaskSpec:
    """The spec of ``name``, or an error that lists the known tasks."""
    try:
        return TASKS[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown {source} {name!r}; known tasks: {', '.join(TASKS)}") from None
