"""The four OGBench tasks of the paper as TorchRL envs, their success criteria and evaluation suites."""

from worlddp.envs.episodes import Episode
from worlddp.envs.gym_env import OGBenchTask
from worlddp.envs.make import make_env
from worlddp.envs.masks import labels_to_masks, masks_to_patches
from worlddp.envs.simulator import LOOKS, RenderBackendError, Simulator
from worlddp.envs.state import ObjectState, SimState
from worlddp.envs.success import Success, cube_success, scene_success
from worlddp.envs.suites import (
    DEFAULT_SUITE_SEED,
    DEFAULT_SUITE_SIZE,
    EpisodeSuite,
    ManifestError,
    generate_suite,
    load_suite,
)
from worlddp.envs.tasks import TASKS, TaskSpec, get_task

__all__ = [
    "DEFAULT_SUITE_SEED",
    "DEFAULT_SUITE_SIZE",
    "LOOKS",
    "TASKS",
    "Episode",
    "EpisodeSuite",
    "ManifestError",
    "OGBenchTask",
    "ObjectState",
    "RenderBackendError",
    "SimState",
    "Simulator",
    "Success",
    "TaskSpec",
    "cube_success",
    "generate_suite",
    "get_task",
    "labels_to_masks",
    "load_suite",
    "make_env",
    "masks_to_patches",
    "scene_success",
]
