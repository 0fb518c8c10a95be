"""The evaluation harness: any method's TorchRL policy over a stored episode suite, run by TorchRL
collectors (one process, or ``workers`` workers of a ``worlddp.collectors`` backend, each taking every
N-th episode), scored the same way.

Each episode runs to the task's budget; results are read at its last step. Episodes reseed torch from
their suite index (``EpisodeSeeding``), so N workers give exactly the numbers of one.
"""

from __future__ import annotations

import math
import os
import platform
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase, TensorDictSequential
from torchrl.envs import EnvBase
from tqdm import tqdm

from worlddp.collectors import make_collector
from worlddp.envs import get_task, keys, make_env
from worlddp.envs.suites import EpisodeSuite
from worlddp.eval.diagnostics import (
    episode_diagnostics,
    failure_level,
    summarise_diagnostics,
)
from worlddp.eval.grasps import CORRECTION_KEYS, correction_picture, grasp_diagnostics, summarise_grasps
from worlddp.figures import line_chart, save_episode_video
from worlddp.policy.keys import IS_INIT, PLAN_SECONDS, SUBGOAL

KEPT = [
    keys.EPISODE_INDEX,
    ("next", keys.SUCCESS),
    ("next", keys.SUCCESS_OGBENCH),
    ("next", keys.CUBES_PLACED),
    ("next", keys.BUTTONS_MATCH),
]
VIDEO_KEYS = [keys.PIXELS, keys.GOAL_PIXELS]


@dataclass
class Method:
    """What the harness needs of a method: its policy, the env settings it was trained for, and (for
    videos) how to turn its current subgoal slots into an entity map."""

    name: str
    task: str
    policy: TensorDictModuleBase
    env_transform: object  # what the policy needs on its env: its state's primer (and e.g. the wrist camera)
    image_size: int | None  # None: states from the simulator (entity-state track), the envs render nothing
    look: str | None
    decode_subgoal: Callable | None = None  # (K, N, d) slots -> (K, g, g) uint8 entity ids
    info: dict = field(default_factory=dict)
    subgoal_images: Callable | None = None  # (K, N, d) slots -> (K, 3, H, W) uint8, a pixel decoder's

    def to(self, device: str | torch.device) -> Method:
        """Moves the policy to ``device``, and the latent envs of its planners with it (their specs too)."""
        self.policy.to(device)
        for module in self.policy.modules():
            if isinstance(module, EnvBase):
                module.to(device)
        return self


def device_name(device: str | None = None) -> str:
    """The card's name when ``device`` is a CUDA device, else the CPU's."""
    if device is not None and torch.device(device).type == "cuda":
        return torch.cuda.get_device_name(device)
    return f"cpu: {platform.processor() or platform.machine()}, {os.cpu_count()} cores (1 torch thread per worker)"


UNRENDERED_SIZE = 64  # the simulator's image size when it never renders


class _EnvFactory:
    """Picklable env constructor for collector workers (the method's env settings and env transform,
    every ``stride``-th suite episode from ``start``)."""

    def __init__(self, method: Method, suite: EpisodeSuite, budget: int, start: int, stride: int, seed: int):
        self.task, self.image_size, self.look = method.task, method.image_size, method.look
        self.transform = method.env_transform
        self.suite, self.budget, self.start, self.stride, self.seed = suite, budget, start, stride, seed

    def __call__(self):
        render = self.image_size is not None
        env = make_env(
            self.task,
            image_size=self.image_size if render else UNRENDERED_SIZE,
            look=self.look if render else "fast",
            seed=self.seed,
            episodes=self.suite,
            budget=self.budget,
            render_masks=False,
            render=render,
            suite_start=self.start,
            suite_stride=self.stride,
        )
        env.append_transform(self.transform.clone())
        return env


class EpisodeSeeding(TensorDictModuleBase):
    """Reseeds torch at the first step of an episode with ``seed + episode_index``, so an episode's random
    draws (DDIM noise, planner samples) do not depend on which worker runs it or what ran before."""

    def __init__(self, seed: int):
        super().__init__()
        self.seed = int(seed)
        self.in_keys, self.out_keys = [IS_INIT, keys.EPISODE_INDEX], []

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        is_init = tensordict.get(IS_INIT)
        if is_init.any():
            episode = tensordict.get(keys.EPISODE_INDEX)[is_init].reshape(-1)[0]
            torch.manual_seed(self.seed + int(episode))
        return tensordict


def rerun_episode(
    method: Method, suite: EpisodeSuite, budget: int, index: int, seed: int = 0, steps: int | None = None
) -> TensorDictBase:
    """Suite episode ``index`` run alone in this process, seeded as ``run_episodes`` seeds it (so it is the
    episode an evaluation recorded): its first ``steps`` steps (default: the whole ``budget``)."""
    env = _EnvFactory(method, suite, budget, index, len(suite), seed)()
    try:
        with torch.no_grad():
            policy = TensorDictSequential(EpisodeSeeding(seed), method.policy)
            return env.rollout(steps or budget, policy, break_when_any_done=False)
    finally:
        env.close()


@dataclass
class Kept:
    """Episodes ``run_episodes`` keeps beyond their records: frames for videos, one grasp correction."""

    videos: dict = field(default_factory=dict)  # suite index -> the episode's frames
    correction: TensorDictBase | None = None  # the first episode with a grasp correction (CORRECTION_KEYS)


def run_episodes(
    method: Method,
    suite: EpisodeSuite,
    budget: int,
    workers: int = 1,
    seed: int = 0,
    video_episodes: int = 0,
    progress: bool = True,
    backend: str = "process",
    options: dict | None = None,
    device: str | None = None,
):
    """(one record per suite episode, ``Kept``: the first ``video_episodes`` episodes' frames and the first
    episode with a grasp correction) from ``workers`` collector workers of a ``worlddp.collectors``
    backend; the policy is moved to and runs on ``device`` (default: where it is), the envs on the CPU."""
    count = len(suite)
    if not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers={workers!r} must be a whole number >= 1 (collector worker processes)")
    workers = min(workers, count)
    if device is not None:
        method.to(device)
    policy = TensorDictSequential(EpisodeSeeding(seed), method.policy)
    factories = [_EnvFactory(method, suite, budget, w, workers, seed) for w in range(workers)]
    collector = make_collector(
        factories,
        policy=policy,
        frames_per_worker=budget,
        rounds=math.ceil(count / workers),
        backend=backend,
        options=options,
        policy_device=device,
    )
    records, kept = {}, Kept()
    bar = tqdm(total=count, desc=f"{method.name} episodes", unit="ep", disable=not progress)
    try:
        for batch in collector:
            for episode in batch.reshape(-1, budget).unbind(0):  # each worker's share is one whole episode
                index = int(episode[0][keys.EPISODE_INDEX].item())
                if index in records:
                    continue  # a worker wrapped around to an episode another one ran
                records[index] = _record(episode, index, suite)
                bar.update(1)
                if index < video_episodes and keys.PIXELS in episode.keys():  # no video without images
                    keep = [k for k in [*VIDEO_KEYS, SUBGOAL] if k in episode.keys(True, True)]
                    kept.videos[index] = episode.select(*keep).clone()
                if kept.correction is None and records[index]["grasp_corrections"]:
                    kept.correction = episode.select(*CORRECTION_KEYS, strict=False).clone()
    finally:
        bar.close()
        collector.shutdown()
    return [records[i] for i in sorted(records)], kept


def _record(episode: TensorDictBase, index: int, suite: EpisodeSuite) -> dict:
    last = episode[-1]["next"]
    plans = episode.get(PLAN_SECONDS, None)
    record = (
        {
            "episode": index,
            "category": suite[index].category,
            "success": bool(last[keys.SUCCESS].item()),
            "success_ogbench": bool(last[keys.SUCCESS_OGBENCH].item()),
            "cubes_placed": int(last[keys.CUBES_PLACED].item()),
            "buttons_match": bool(last[keys.BUTTONS_MATCH].item()),
            "steps": episode.shape[0],
            "plan_seconds": [] if plans is None else [float(s) for s in plans.flatten() if s > 0],
        }
        | episode_diagnostics(episode, suite.task)
        | grasp_diagnostics(episode, suite.task)
    )
    record["failure_level"] = failure_level(record)
    return record


def summarise(records: list[dict], task: str, num_cubes: int) -> dict:
    """Success by both criteria, and the task's own breakdowns, and planning-time statistics."""
    n = len(records)
    rate = lambda rows, key: sum(r[key] for r in rows) / max(1, len(rows))  # noqa: E731
    out = {"episodes": n, "success": rate(records, "success"), "success_ogbench": rate(records, "success_ogbench")}
    if task == "cube-triple":
        for k in range(1, num_cubes + 1):
            out[f"at_least_{k}_cubes"] = sum(r["cubes_placed"] >= k for r in records) / n
    if task == "scene-direct":
        for category in ("button", "drawer", "window"):
            rows = [r for r in records if r["category"] == category]
            out[f"success_{category}"] = rate(rows, "success") if rows else None
            out[f"episodes_{category}"] = len(rows)
        for button in (0, 1):  # the button a button episode toggles (its distance at the start: 1)
            rows = [r for r in records if r["category"] == "button" and r["initial_distance"][button] > 0]
            out[f"success_button_{button}"] = rate(rows, "success") if rows else None
            out[f"episodes_button_{button}"] = len(rows)
    if task == "scene-composite":
        out["button_press"] = rate(records, "buttons_match")
    if task in ("scene-direct", "scene-composite"):
        for name in ("drawer", "window"):  # opening needs the handle held, closing only a push
            for way, opens in (("open", True), ("close", False)):
                rows = [r for r in records if r["category"] == name and r[f"{name}_opens"] is opens]
                out[f"success_{name}_{way}"] = rate(rows, "success") if rows else None
                out[f"episodes_{name}_{way}"] = len(rows)
    out |= summarise_diagnostics(records) | summarise_grasps(records)
    plans = [s for r in records for s in r["plan_seconds"]]
    out["plans"] = len(plans)
    out["plan_seconds_median"] = statistics.median(plans) if plans else None
    out["plan_seconds_max"] = max(plans) if plans else None
    return out


def evaluate_method(
    method: Method,
    suite: EpisodeSuite,
    budget: int,
    out_dir: Path,
    workers: int = 1,
    seed: int = 0,
    videos: int = 2,
    backend: str = "process",
    options: dict | None = None,
    device: str | None = None,
) -> dict:
    began = time.perf_counter()
    records, kept = run_episodes(
        method, suite, budget, workers, seed, videos, backend=backend, options=options, device=device
    )
    wall = time.perf_counter() - began
    metrics = {
        "method": method.name,
        "task": method.task,
        **method.info,
        "budget": budget,
        "workers": workers,
        "backend": backend,
        "seed": seed,
    }
    num_cubes = sum(name.startswith("cube") for name in get_task(method.task).objects)
    metrics |= summarise(records, method.task, num_cubes)
    metrics |= {"device": device_name(device), "wall_seconds": wall, "per_episode": records}
    for index, episode in kept.videos.items():
        save_episode_video(
            episode, out_dir / f"episode_{index:03d}.gif", method.decode_subgoal, subgoal_images=method.subgoal_images
        )
    if kept.correction is not None:
        correction_picture(kept.correction, method.task).save(out_dir / "grasp_correction.png")
    distance_plot(records[:DISTANCE_PLOT_EPISODES], method.task).save(out_dir / "distance.png")
    return metrics


DISTANCE_PLOT_EPISODES = 6


def distance_plot(records: list[dict], task: str):
    """The scored objects' mean distance to their goals over each episode's steps."""
    unit = "m, buttons 0/1" if get_task(task).is_scene else "m"
    series = {
        f"episode {r['episode']} ({'success' if r['success'] else r['failure_level']})": (
            list(range(1, len(r["distance_curve"]) + 1)),
            r["distance_curve"],
        )
        for r in records
    }
    return line_chart(f"{task}: scored objects' distance to the goal ({unit}) per step", series)
