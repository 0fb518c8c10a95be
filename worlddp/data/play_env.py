"""``PlayEnv``: the state-only TorchRL env of the play-data pass (no rendering).

Each reset starts the next episode id of the env's list with OGBench's own data-collection
randomisation, seeded by (seed, task, episode id) so that an episode is the same whichever worker runs it
and however often; with ``starts_from`` the arm and objects are then put where a frame of that play
dataset had them (``worlddp.data.play_starts``). The action has two entries: the 5-D arm ``action`` and
``retarget``, the play policy's signal that its sub-task ended; the env then draws the next sub-task
target, as OGBench's play generator does after ``agent.done``.
"""

from __future__ import annotations

import zlib
from collections.abc import Sequence

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Binary, Bounded, Composite, Unbounded
from torchrl.envs import EnvBase

from worlddp.data import keys as dk
from worlddp.data.play_starts import PlayFrameStarts
from worlddp.envs import keys
from worlddp.envs.tasks import get_task

TARGET_TASKS = ("cube", "button", "drawer", "window")  # OGBench's privileged/target_task values
# OGBench info keys its oracles read; per-cube and per-button keys are added for the scene at hand.
_ORACLE_INFO = (
    "proprio/effector_pos",
    "proprio/effector_yaw",
    "proprio/gripper_opening",
    "proprio/gripper_contact",
    "time",
    "privileged/target_block",
    "privileged/target_block_pos",
    "privileged/target_block_yaw",
)
_SCENE_ORACLE_INFO = (
    "privileged/target_button",
    "privileged/target_button_state",
    "privileged/target_button_top_pos",
    "privileged/drawer_handle_pos",
    "privileged/drawer_handle_yaw",
    "privileged/target_drawer_handle_pos",
    "privileged/window_handle_pos",
    "privileged/window_handle_yaw",
    "privileged/target_window_handle_pos",
    "privileged/button_0_state",
    "privileged/button_1_state",
)
_VECTOR_SUFFIXES = ("_pos",)  # xyz positions; every other entry is a scalar (yaws, states, ids, time)
_INT_INFO = {
    "privileged/target_block",
    "privileged/target_button",
    "privileged/target_button_state",
    "privileged/button_0_state",
    "privileged/button_1_state",
}


def oracle_layout(num_cubes: int, is_scene: bool) -> list[tuple[str, int]]:
    """(info key, length) of each OGBench info entry the oracles read, in the order of the flat
    ``oracle_info`` vector the env emits (integers are stored as floats and restored by the policy)."""
    cubes = tuple(f"privileged/block_{i}_{q}" for i in range(num_cubes) for q in ("pos", "yaw"))
    names = _ORACLE_INFO + cubes + (_SCENE_ORACLE_INFO if is_scene else ())
    return [(name, 3 if name.endswith(_VECTOR_SUFFIXES) else 1) for name in names]


def unpack_oracle_info(vector: np.ndarray, layout: list[tuple[str, int]]) -> dict:
    """The OGBench info dict from the flat vector (integers restored)."""
    info, start = {}, 0
    for name, size in layout:
        value = vector[start : start + size]
        info[name] = int(value[0]) if name in _INT_INFO else value
        start += size
    return info


def episode_rng(seed: int, task: str, episode: int) -> np.random.Generator:
    """The generator of one play episode: a function of (seed, task, episode id) only."""
    return np.random.default_rng([seed, zlib.crc32(task.encode()), episode])


class PlayEnv(EnvBase):
    """State-only play env of one task.

    Args:
        task: worlddp task name.
        episode_ids: the episodes this env runs, in order (negative ids are throwaway padding).
        episode_len: steps per episode (truncation).
        seed: the collection seed.
        starts_from: a play dataset whose train frames start the episodes (None: OGBench's reset).
        goal_offset: with ``starts_from``, steps from a start frame to its goal frame (the frames drawn
            leave room for it).
    """

    def __init__(
        self,
        task: str,
        episode_ids: Sequence[int],
        episode_len: int,
        seed: int,
        starts_from: str | None = None,
        goal_offset: int = 100,
    ):
        super().__init__(device="cpu", batch_size=())
        self.task_spec = get_task(task)
        self.sim = self.task_spec.make_simulator(image_size=64, look="fast", mode="data_collection")
        self.episode_ids = list(episode_ids)
        self.episode_len = int(episode_len)
        self.seed_ = int(seed)
        self._cursor = 0
        self._oracle_layout = oracle_layout(self.sim.num_cubes, self.sim.is_scene)
        self._starts = None if starts_from is None else PlayFrameStarts(starts_from, task, seed, goal_offset)
        self._make_specs()

    # ---------------------------------------------------------------------------------------- specs
    def _make_specs(self) -> None:
        sim, n_obj = self.sim, self.sim.num_objects
        f32 = dict(dtype=torch.float32)
        state = {
            dk.EPISODE: Unbounded((1,), dtype=torch.int64),
            dk.STEP: Unbounded((1,), dtype=torch.int64),
            dk.SUBTASK: Unbounded((1,), dtype=torch.int64),
            dk.TARGET_TASK: Unbounded((1,), dtype=torch.int64),
            keys.EE_POS: Unbounded((3,), **f32),
            keys.EE_YAW: Unbounded((1,), **f32),
            keys.EE_VEL: Unbounded((3,), **f32),
            keys.GRIPPER_STATE: Unbounded((1,), **f32),
            keys.CONTACT: Binary(n=n_obj, shape=(n_obj,), dtype=torch.bool),
            keys.QPOS: Unbounded((sim.model.nq,), **f32),
            keys.QVEL: Unbounded((sim.model.nv,), **f32),
            keys.CUBE_POS: Unbounded((sim.num_cubes, 3), **f32),
        }
        if sim.is_scene:
            state[keys.BUTTON_STATES] = Unbounded((2,), dtype=torch.int64)
            state[keys.DRAWER_POS] = Unbounded((1,), **f32)
            state[keys.WINDOW_POS] = Unbounded((1,), **f32)
        state[dk.ORACLE_INFO] = Unbounded((sum(size for _, size in self._oracle_layout),), dtype=torch.float64)
        self.observation_spec = Composite(state)
        self.full_action_spec = Composite(
            {
                dk.ACTION: Bounded(-1.0, 1.0, (5,), dtype=torch.float32),
                dk.RETARGET: Binary(n=1, shape=(1,), dtype=torch.bool),
            }
        )
        self.reward_spec = Unbounded((1,), dtype=torch.float32)
        flag = Binary(n=1, shape=(1,), dtype=torch.bool)
        self.full_done_spec = Composite(done=flag.clone(), terminated=flag.clone(), truncated=flag.clone())

    # ------------------------------------------------------------------------------------- dynamics
    def _observe(self) -> TensorDict:
        sim = self.sim
        state, objects, info = sim.get_state(), sim.object_state(), sim.ob_info()
        out = {
            dk.EPISODE: torch.tensor([self._episode_id]),
            dk.STEP: torch.tensor([self._t]),
            dk.SUBTASK: torch.tensor([self._subtask_index]),
            dk.TARGET_TASK: torch.tensor([TARGET_TASKS.index(info["privileged/target_task"])]),
            keys.CONTACT: torch.from_numpy(sim.contacts()),
            keys.QPOS: torch.from_numpy(state.qpos.astype(np.float32)),
            keys.QVEL: torch.from_numpy(state.qvel.astype(np.float32)),
            keys.CUBE_POS: torch.from_numpy(objects.cube_pos.astype(np.float32)),
            **{k: torch.from_numpy(v) for k, v in sim.proprio().items()},
        }
        if sim.is_scene:
            out[keys.BUTTON_STATES] = torch.from_numpy(state.button_states)
            out[keys.DRAWER_POS] = torch.tensor([objects.drawer_pos], dtype=torch.float32)
            out[keys.WINDOW_POS] = torch.tensor([objects.window_pos], dtype=torch.float32)
        vector = np.concatenate([np.atleast_1d(info[name]) for name, _ in self._oracle_layout]).astype(np.float64)
        out[dk.ORACLE_INFO] = torch.from_numpy(vector)
        return TensorDict(out, batch_size=())

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        self._episode_id = self.episode_ids[self._cursor % len(self.episode_ids)]
        self._cursor += 1
        rng = episode_rng(self.seed_, self.task_spec.name, self._episode_id)
        low, high = self.task_spec.play_stack_prob
        self._p_stack = float(rng.uniform(low, high))
        self.sim.play_reset(rng)
        if self._starts is not None:
            self.sim.set_state(self._starts.start_state(self._episode_id))
        self._t, self._subtask_index = 0, 0
        td = self._observe()
        td.update(self.full_done_spec.zero())
        return td

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        self.sim.step(tensordict[dk.ACTION].detach().cpu().numpy())
        if bool(tensordict[dk.RETARGET].item()):
            self.sim.set_new_target(p_stack=self._p_stack)
            self._subtask_index += 1
        self._t += 1
        td = self._observe()
        truncated = torch.tensor([self._t >= self.episode_len])
        td.set("reward", torch.zeros(1))
        td.set("truncated", truncated)
        td.set("terminated", torch.zeros(1, dtype=torch.bool))
        td.set("done", truncated.clone())
        return td

    def _set_seed(self, seed: int | None) -> None:  # episodes are seeded by id; nothing global to seed
        return None

    def close(self, *, raise_if_closed: bool = True) -> None:
        self.sim.close()
        super().close(raise_if_closed=raise_if_closed)
