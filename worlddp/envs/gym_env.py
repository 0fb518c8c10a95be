"""``OGBenchTask``: a gymnasium env that resets into (start, goal) episodes of one worlddp task and
observes pixels, the goal image, entity masks, contacts, proprioception, success and privileged state."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from worlddp.envs import keys
from worlddp.envs.entities import ENTITY_WIDTH, EntityLayout, simulator_features
from worlddp.envs.episodes import Episode
from worlddp.envs.suites import (
    EpisodeSuite,
    check_suite_fits,
    load_suite,
    sample_unsolved_episode,
    task_rng,
)
from worlddp.envs.tasks import get_task


def _box(shape, dtype, low=-np.inf, high=np.inf) -> spaces.Box:
    return spaces.Box(low=low, high=high, shape=shape, dtype=dtype)


def channels_first(image: np.ndarray) -> np.ndarray:
    """(H, W, 3) -> (3, H, W), contiguous (torch.distributed sends only contiguous tensors)."""
    return np.ascontiguousarray(image.transpose(2, 0, 1))


class OGBenchTask(gym.Env):
    """A worlddp task as a gymnasium env (use ``worlddp.envs.make_env`` for the TorchRL env).

    Args:
        task: one of ``worlddp.envs.TASKS``.
        image_size: square render size (default 224, the paper's).
        look: ``faithful`` or ``fast`` (no shadows, no multisampling).
        episodes: an ``EpisodeSuite`` or the path of a manifest: resets take its episodes in order
            (cycling), or the one named by ``reset(options={"episode": i})``. None: every reset draws a
            fresh unsolved episode from the env's seeded generator. A seeded reset (``set_seed``) goes
            back to the first episode without using it up.
        suite_start, suite_stride: resets take episodes start, start + stride, ... (one evaluation
            worker of several); ``episode_index`` is always the index in the whole suite.
        render_masks: also render ``entity_masks`` (a segmentation pass, ~20 ms per frame on a CPU);
            when False the key holds zeros.
        render: False observes no images at all (no ``pixels``, ``goal_pixels``, ``entity_masks``): the
            entity-state track, physics only.

    Bool observations are emitted as uint8 (gymnasium has no bool Box); ``make_env`` casts them.
    The reward is the paper's success at the step (play and evaluation are reward-free otherwise).
    """

    metadata = {"render_modes": []}

    def __init__(
        self,
        task: str,
        image_size: int = 224,
        look: str = "faithful",
        episodes: EpisodeSuite | str | Path | None = None,
        render_masks: bool = True,
        suite_start: int = 0,
        suite_stride: int = 1,
        render: bool = True,
    ):
        if suite_start < 0 or suite_stride < 1:
            raise ValueError(f"suite_start={suite_start} must be >= 0 and suite_stride={suite_stride} >= 1")
        self._suite_start, self._suite_stride = suite_start, suite_stride
        self.task_spec = get_task(task)
        self.sim = self.task_spec.make_simulator(image_size, look)
        if isinstance(episodes, (str, Path)):
            episodes = load_suite(episodes, task=self.task_spec.name)
        elif episodes is not None and episodes.task != self.task_spec.name:
            raise ValueError(f"episode suite of task {episodes.task!r} given to a {self.task_spec.name!r} env")
        if episodes is not None:
            check_suite_fits(episodes, self.sim)
        self.suite = episodes
        self.render_images = render
        self.render_masks = render_masks and render
        self.entity_layout = EntityLayout.of(self.task_spec, self.sim)
        self._goal_features: np.ndarray | None = None
        self.episode: Episode | None = None
        self.goal_entity_labels: np.ndarray | None = None
        self._resets = 0
        self._goal_pixels: np.ndarray | None = None
        self._goal_objects = None
        self.action_space = spaces.Box(-1.0, 1.0, shape=(5,), dtype=np.float32)
        self.observation_space = self._make_observation_space()

    # ------------------------------------------------------------------------------------- spaces
    def _make_observation_space(self) -> spaces.Dict:
        size, sim = self.sim.image_size, self.sim
        image = _box((3, size, size), np.uint8, 0, 255)
        flag = _box((1,), np.uint8, 0, 1)
        privileged = {
            "qpos": _box((sim.model.nq,), np.float32),
            "qvel": _box((sim.model.nv,), np.float32),
            "cube_pos": _box((sim.num_cubes, 3), np.float32),
            "goal_cube_pos": _box((sim.num_cubes, 3), np.float32),
        }
        if sim.is_scene:
            for prefix in ("", "goal_"):
                privileged[f"{prefix}button_states"] = _box((2,), np.int64, 0, 1)
                privileged[f"{prefix}drawer_pos"] = _box((1,), np.float32)
                privileged[f"{prefix}window_pos"] = _box((1,), np.float32)
        entities = _box((len(self.task_spec.entities), ENTITY_WIDTH), np.float32)
        images = {
            keys.PIXELS: image,
            keys.GOAL_PIXELS: image,
            keys.ENTITY_MASKS: _box((len(self.task_spec.entities), size, size), np.uint8, 0, 1),
        }
        return spaces.Dict(
            {
                **(images if self.render_images else {}),
                keys.ENTITY_STATE: entities,
                keys.GOAL_ENTITY_STATE: entities,
                keys.CONTACT: _box((sim.num_objects,), np.uint8, 0, 1),
                keys.SUCCESS: flag,
                keys.SUCCESS_OGBENCH: flag,
                keys.CUBES_PLACED: _box((1,), np.int64, 0, sim.num_cubes),
                keys.BUTTONS_MATCH: flag,
                keys.EE_POS: _box((3,), np.float32),
                keys.EE_YAW: _box((1,), np.float32),
                keys.EE_VEL: _box((3,), np.float32),
                keys.GRIPPER_STATE: _box((1,), np.float32, 0.0, 1.0),
                keys.EPISODE_INDEX: _box((1,), np.int64, 0, np.iinfo(np.int64).max),
                keys.PRIVILEGED: spaces.Dict(privileged),
            }
        )

    # --------------------------------------------------------------------------------- episodes
    def _next_episode(self, options: dict | None) -> tuple[int, Episode]:
        requested = (options or {}).get("episode")
        if self.suite is None:
            if requested is not None:
                raise ValueError("reset(options={'episode': i}) needs an env made with episodes=MANIFEST")
            return self._resets, sample_unsolved_episode(self.task_spec, self.sim, self.np_random)
        position = self._suite_start + self._resets * self._suite_stride
        index = position % len(self.suite) if requested is None else int(requested)
        if not 0 <= index < len(self.suite):
            raise ValueError(f"episode {index} is out of range: the suite has {len(self.suite)} episodes")
        return index, self.suite[index]

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self.np_random = task_rng(self.task_spec.name, seed)
            self._resets = 0
        self._episode_index, self.episode = self._next_episode(options)
        self._resets = 0 if seed is not None else self._resets + 1
        sim = self.sim
        sim.set_state(self.episode.goal)
        self._goal_objects = sim.object_state()
        self._goal_features = simulator_features(self.entity_layout, sim).numpy()
        self._goal_pixels = channels_first(sim.render()) if self.render_images else None
        self.goal_entity_labels = sim.render_labels() if self.render_masks else None
        sim.set_state(self.episode.start)
        sim.set_goal(self._goal_objects)
        return self._observe(), {}

    def step(self, action):
        """One env step. ``action`` (5,): end-effector dx, dy, dz, yaw rate and gripper, each in [-1, 1];
        values outside the box are clipped by OGBench's controller (as its own envs do)."""
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (5,):
            raise ValueError(
                f"{self.task_spec.name}: an action of shape {action.shape}; the env takes one action of shape (5,) "
                "per step "
                "(dx, dy, dz, yaw rate, gripper, each in [-1, 1])"
            )
        if not np.isfinite(action).all():
            raise ValueError(
                f"{self.task_spec.name}: action {action.tolist()} is not finite (NaN or inf); check the policy that "
                "produced it"
            )
        self.sim.step(action)
        obs = self._observe()
        return obs, float(obs[keys.SUCCESS][0]), False, False, {}

    # ------------------------------------------------------------------------------ observation
    def _images(self) -> dict:
        """The current frame, the goal image and the entity masks (none when the env does not render)."""
        if not self.render_images:
            return {}
        sim, num_entities = self.sim, len(self.task_spec.entities)
        if self.render_masks:
            labels = sim.render_labels()
            masks = (labels[None] == np.arange(num_entities, dtype=np.uint8)[:, None, None]).astype(np.uint8)
        else:
            masks = np.zeros((num_entities, sim.image_size, sim.image_size), dtype=np.uint8)
        return {
            keys.PIXELS: channels_first(sim.render()),
            keys.GOAL_PIXELS: self._goal_pixels,
            keys.ENTITY_MASKS: masks,
        }

    def _observe(self) -> dict:
        sim, goal = self.sim, self._goal_objects
        objects = sim.object_state()
        result = self.task_spec.success(objects, goal)
        state = sim.get_state()
        privileged = {
            "qpos": state.qpos.astype(np.float32),
            "qvel": state.qvel.astype(np.float32),
            "cube_pos": objects.cube_pos.astype(np.float32),
            "goal_cube_pos": np.asarray(goal.cube_pos, dtype=np.float32),
        }
        if sim.is_scene:
            for prefix, obj in (("", objects), ("goal_", goal)):
                privileged[f"{prefix}button_states"] = np.asarray(obj.button_states, dtype=np.int64)
                privileged[f"{prefix}drawer_pos"] = np.array([obj.drawer_pos], dtype=np.float32)
                privileged[f"{prefix}window_pos"] = np.array([obj.window_pos], dtype=np.float32)
        return {
            **self._images(),
            keys.ENTITY_STATE: simulator_features(self.entity_layout, sim).numpy(),
            keys.GOAL_ENTITY_STATE: self._goal_features,
            keys.CONTACT: sim.contacts().astype(np.uint8),
            keys.SUCCESS: np.array([result.success], dtype=np.uint8),
            keys.SUCCESS_OGBENCH: np.array([result.success_ogbench], dtype=np.uint8),
            keys.CUBES_PLACED: np.array([result.cubes_placed], dtype=np.int64),
            keys.BUTTONS_MATCH: np.array([result.buttons_match], dtype=np.uint8),
            **sim.proprio(),
            keys.EPISODE_INDEX: np.array([self._episode_index], dtype=np.int64),
            keys.PRIVILEGED: privileged,
        }

    def close(self):
        self.sim.close()
