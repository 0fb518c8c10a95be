"""Seeded evaluation suites and their JSON manifests.

A manifest holds, per episode, the start and goal simulator states (``qpos``, ``qvel`` and, for the
scene, the button states) and the goal's category. The goal image and the targets are derived from the
goal state when an env resets into the episode, so a manifest is look- and resolution-independent.
"""

from __future__ import annotations

import json
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from worlddp.envs.episodes import Episode
from worlddp.envs.simulator import Simulator
from worlddp.envs.tasks import TaskSpec, get_task

MANIFEST_FORMAT = "worlddp-episodes"
MANIFEST_VERSION = 1
DEFAULT_SUITE_SIZE = 50
DEFAULT_SUITE_SEED = 1000  # the "test suite" of each task; play data uses other seeds
MAX_SAMPLING_TRIES = 1000


class ManifestError(ValueError):
    """A manifest that cannot be used: unreadable, malformed, or made for another task."""


@dataclass
class EpisodeSuite:
    """An ordered list of episodes of one task; ``source`` is the manifest it was read from, if any;
    ``provenance`` says how the episodes were made (trajectory suites: the play episodes they come from)."""

    task: str
    seed: int | None
    episodes: list[Episode]
    source: str | None = field(default=None, compare=False)
    provenance: dict | None = None

    @property
    def kind(self) -> str:
        """``trajectory``, ``play`` or ``layout`` (random layouts, the default of ``generate_suite``)."""
        return (self.provenance or {}).get("kind", "layout")

    def head(self, count: int) -> EpisodeSuite:
        """The first ``count`` episodes."""
        return EpisodeSuite(self.task, self.seed, self.episodes[:count], self.source, self.provenance)

    def __len__(self) -> int:
        return len(self.episodes)

    def __getitem__(self, index: int) -> Episode:
        return self.episodes[index]

    def to_json(self) -> dict:
        return {
            "format": MANIFEST_FORMAT,
            "version": MANIFEST_VERSION,
            "task": self.task,
            "seed": self.seed,
            "num_episodes": len(self.episodes),
            "provenance": self.provenance,
            "episodes": [episode.to_json() for episode in self.episodes],
        }

    def save(self, path: str | Path) -> Path:
        """Write the manifest; refuses to overwrite a file that is not a manifest of the same task."""
        path = Path(path)
        if path.exists():
            existing = load_suite(path)  # raises if the file is something else
            if existing.task != self.task:
                raise ManifestError(f"{path} already holds a {existing.task} manifest; choose another path")
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(path.suffix + ".tmp")
        tmp.write_text(json.dumps(self.to_json()))
        tmp.replace(path)
        return path


def task_rng(task: str, seed: int) -> np.random.Generator:
    """The episode generator of ``task`` for ``seed``: tasks with the same seed draw unrelated episodes."""
    return np.random.default_rng([seed, zlib.crc32(task.encode())])


def sample_unsolved_episode(spec: TaskSpec, sim: Simulator, rng: np.random.Generator) -> Episode:
    """Draw episodes until one whose start does not already satisfy the goal (paper criterion)."""
    for _ in range(MAX_SAMPLING_TRIES):
        episode = spec.sample_episode(sim, rng)
        sim.set_state(episode.goal)
        goal = sim.object_state()
        sim.set_state(episode.start)
        if not spec.success(sim.object_state(), goal).success:
            return episode
    raise RuntimeError(f"{spec.name}: no unsolved episode in {MAX_SAMPLING_TRIES} draws")


def generate_suite(
    task: str, num_episodes: int = DEFAULT_SUITE_SIZE, seed: int = DEFAULT_SUITE_SEED, sim: Simulator | None = None
) -> EpisodeSuite:
    """The seeded suite of ``num_episodes`` episodes of ``task`` (physics only: no rendering)."""
    spec = get_task(task)
    if num_episodes < 1:
        raise ValueError(f"num_episodes={num_episodes} must be at least 1")
    own_sim = sim is None
    sim = sim or spec.make_simulator(image_size=64, look="fast")
    try:
        rng = task_rng(spec.name, seed)
        episodes = [sample_unsolved_episode(spec, sim, rng) for _ in range(num_episodes)]
    finally:
        if own_sim:
            sim.close()
    return EpisodeSuite(task=spec.name, seed=seed, episodes=episodes)


def load_suite(path: str | Path, task: str | None = None) -> EpisodeSuite:
    """Read a manifest; with ``task``, refuse one made for another task."""
    path = Path(path)
    if not path.is_file():
        raise ManifestError(
            f"episode manifest {path} does not exist; write one with `python recipes/make_suite.py task=... out={path}`"
        )
    try:
        data = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise ManifestError(f"episode manifest {path} is not valid JSON: {error}") from None
    if not isinstance(data, dict) or data.get("format") != MANIFEST_FORMAT:
        raise ManifestError(f'{path} is not a worlddp episode manifest (expected "format": "{MANIFEST_FORMAT}")')
    if data.get("version") != MANIFEST_VERSION:
        raise ManifestError(
            f"{path} has manifest version {data.get('version')!r}; this worlddp reads {MANIFEST_VERSION}"
        )
    manifest_task = data.get("task")
    get_task(manifest_task, source=f"task in manifest {path}")
    if task is not None and manifest_task != task:
        raise ManifestError(
            f"episode manifest {path} holds {manifest_task} episodes, but it was given to a {task} env; "
            f"use a {task} manifest (`python recipes/make_suite.py task={task}`)"
        )
    raw = data.get("episodes")
    if not isinstance(raw, list) or not raw:
        raise ManifestError(f'episode manifest {path} has no episodes (expected a non-empty list under "episodes")')
    episodes = []
    for index, item in enumerate(raw):
        try:
            episodes.append(Episode.from_json(item))
        except (KeyError, TypeError, ValueError) as error:
            raise ManifestError(
                f"episode {index} of manifest {path} is malformed ({type(error).__name__}: {error}); each episode "
                "needs start and goal with qpos and qvel lists (and button_states for scene tasks)"
            ) from None
    return EpisodeSuite(
        task=manifest_task,
        seed=data.get("seed"),
        episodes=episodes,
        source=str(path),
        provenance=data.get("provenance"),
    )


def check_suite_fits(suite: EpisodeSuite, sim: Simulator) -> None:
    """Raise if any episode's states do not fit the simulator (wrong task, edited file)."""
    where = f"manifest {suite.source}" if suite.source else "episode suite"
    for index, episode in enumerate(suite.episodes):
        for name, state in (("start", episode.start), ("goal", episode.goal)):
            if state.qpos.shape != (sim.model.nq,) or state.qvel.shape != (sim.model.nv,):
                raise ManifestError(
                    f"episode {index} of {where}: {name} has qpos of length {state.qpos.size} and qvel of length "
                    f"{state.qvel.size}, but {suite.task} needs {sim.model.nq} and {sim.model.nv}"
                )
            if sim.is_scene and (state.button_states is None or state.button_states.shape != (2,)):
                raise ManifestError(f"episode {index} of {where}: {name} needs button_states with 2 entries")
