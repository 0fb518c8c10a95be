"""``make_env``: a worlddp task as a TorchRL ``TransformedEnv``."""

from __future__ import annotations

from pathlib import Path

import torch
from torchrl.envs import (
    Compose,
    DTypeCastTransform,
    GymWrapper,
    InitTracker,
    StepCounter,
    TransformedEnv,
)

from worlddp.envs import keys
from worlddp.envs.gym_env import OGBenchTask
from worlddp.envs.suites import EpisodeSuite
from worlddp.envs.tasks import get_task


def make_env(
    task: str,
    *,
    image_size: int = 224,
    look: str = "faithful",
    seed: int | None = None,
    episodes: EpisodeSuite | str | Path | None = None,
    budget: int | None = None,
    render_masks: bool = True,
    render: bool = True,
    suite_start: int = 0,
    suite_stride: int = 1,
    device: str | torch.device = "cpu",
) -> TransformedEnv:
    """Build the TorchRL env of ``task`` (``cube-single``, ``cube-triple``, ``scene-direct``, ``scene-composite``).

    The base env is ``GymWrapper(OGBenchTask(...))``; the transforms cast its flag observations to bool,
    truncate at the task's budget (``StepCounter``) and mark first steps (``InitTracker``). Keys, shapes
    and dtypes are listed in ``worlddp.envs.keys``.

    Args:
        task: the task name.
        image_size: square render size in pixels (paper 224; tests 64).
        look: ``faithful`` (stable-worldmodel look: shadows, 4x multisampling) or ``fast`` (neither).
        seed: seeds the episode generator (and resets the suite position).
        episodes: an ``EpisodeSuite`` or a manifest path to reset into, in order; None samples episodes.
        budget: steps before truncation; None takes the task's (200 / 600 / 200 / 400).
        render_masks: render ``entity_masks`` (segmentation pass); False fills it with zeros.
        render: False renders nothing (no image keys): the entity-state track, physics only.
        suite_start, suite_stride: resets take the suite's episodes start, start + stride, ... (one of
            several evaluation workers).
        device: where the env's tensors live.
    """
    spec = get_task(task)
    budget = spec.budget if budget is None else int(budget)
    if budget < 1:
        raise ValueError(f"budget={budget} must be a positive number of steps")
    base = GymWrapper(
        OGBenchTask(
            spec.name,
            image_size=image_size,
            look=look,
            episodes=episodes,
            render_masks=render_masks,
            render=render,
            suite_start=suite_start,
            suite_stride=suite_stride,
        ),
        device=device,
    )
    env = TransformedEnv(
        base,
        Compose(
            DTypeCastTransform(
                torch.uint8, torch.bool, in_keys=[k for k in keys.BOOL_KEYS if render or k != keys.ENTITY_MASKS]
            ),
            StepCounter(max_steps=budget),
            InitTracker(),
        ),
    )
    if seed is not None:
        env.set_seed(seed)
    return env
