"""Play policies over ``PlayEnv`` observations: ``OraclePlayPolicy``, OGBench's scripted oracles, and
``ActionReplayPolicy``, another dataset's recorded actions played from this episode's start.

Per sub-task ``OraclePlayPolicy`` builds the oracle of the current target (cube, button, drawer or window) from the
OGBench info the env exposes under ``"oracle"``, acts with it, and sets ``retarget`` when the oracle is
done. Oracle randomness (plans, Markov noise) comes from numpy's global generator, which is reseeded
from (seed, task, episode, sub-task) whenever a sub-task starts, so an episode replays exactly.
"""

from __future__ import annotations

import zlib

import numpy as np
import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from worlddp.data import keys as dk
from worlddp.data.play_env import TARGET_TASKS, oracle_layout, unpack_oracle_info
from worlddp.envs.simulator import make_ogbench_env
from worlddp.envs.tasks import get_task

ORACLE_KINDS = ("plan", "markov")
REPLAY = "replay"  # the play kind of ``ActionReplayPolicy``
PLANNER = "planner"  # the play kind of ``worlddp.policy.plan_play.PlannerPlayPolicy`` (a world model's plans)
MARKOV_MIN_NORM = 0.4  # OGBench's noisy-dataset setting


def _make_oracles(kind: str, env, noise: float, is_scene: bool) -> dict:
    from ogbench.manipspace.oracles.markov.button_markov import ButtonMarkovOracle
    from ogbench.manipspace.oracles.markov.cube_markov import CubeMarkovOracle
    from ogbench.manipspace.oracles.markov.drawer_markov import DrawerMarkovOracle
    from ogbench.manipspace.oracles.markov.window_markov import WindowMarkovOracle
    from ogbench.manipspace.oracles.plan.button_plan import ButtonPlanOracle
    from ogbench.manipspace.oracles.plan.cube_plan import CubePlanOracle
    from ogbench.manipspace.oracles.plan.drawer_plan import DrawerPlanOracle
    from ogbench.manipspace.oracles.plan.window_plan import WindowPlanOracle

    if kind == "plan":
        make = dict(cube=CubePlanOracle, button=ButtonPlanOracle, drawer=DrawerPlanOracle, window=WindowPlanOracle)
        oracles = {name: cls(env=env, noise=noise, noise_smoothing=0.5) for name, cls in make.items()}
    else:
        make = dict(
            cube=CubeMarkovOracle, button=ButtonMarkovOracle, drawer=DrawerMarkovOracle, window=WindowMarkovOracle
        )
        oracles = {name: cls(env=env, min_norm=MARKOV_MIN_NORM) for name, cls in make.items()}
        if is_scene:
            oracles["cube"] = CubeMarkovOracle(env=env, min_norm=MARKOV_MIN_NORM, max_step=100)
    return oracles if is_scene else {"cube": oracles["cube"]}


class OraclePlayPolicy(TensorDictModuleBase):
    """Play policy of one task.

    Args:
        task: worlddp task name.
        seed: the collection seed (the same as the env's).
        oracle: ``plan`` (OGBench's "play" data: a keyframe plan with smoothed noise ``noise``) or
            ``markov`` (OGBench's "noisy" data: closed-loop oracle plus Gaussian action noise of a
            per-episode level drawn from U(0, ``noise``)).
        noise: noise level (OGBench default 0.1).
    """

    def __init__(self, task: str, seed: int, oracle: str = "plan", noise: float = 0.1):
        super().__init__()
        if oracle not in ORACLE_KINDS:
            raise ValueError(f"oracle={oracle!r} is not one of {ORACLE_KINDS}")
        spec = get_task(task)
        self.task, self.seed, self.kind, self.noise = spec.name, int(seed), oracle, float(noise)
        # The oracles read only constants (sampling bounds, control dt, action scaling) off an env instance.
        constants = make_ogbench_env(spec.ogbench_id, mode="data_collection")
        self._oracles = _make_oracles(oracle, constants, self.noise, spec.is_scene)
        self._layout = oracle_layout(len([o for o in spec.objects if o.startswith("cube")]), spec.is_scene)
        self.in_keys = [dk.EPISODE, dk.SUBTASK, dk.TARGET_TASK, dk.ORACLE_INFO]
        self.out_keys = [dk.ACTION, dk.RETARGET]
        self._current: dict[int, tuple] = {}  # batch position -> (episode, subtask, oracle, markov noise)

    def _info(self, td: TensorDictBase) -> dict:
        info = unpack_oracle_info(td[dk.ORACLE_INFO].numpy(), self._layout)
        info["privileged/target_task"] = TARGET_TASKS[int(td[dk.TARGET_TASK].item())]
        return info

    def _act(self, slot: int, td: TensorDictBase) -> tuple[np.ndarray, bool]:
        episode, subtask = int(td[dk.EPISODE].item()), int(td[dk.SUBTASK].item())
        info = self._info(td)
        current = self._current.get(slot)
        if current is None or current[:2] != (episode, subtask):
            np.random.seed(zlib.crc32(f"{self.seed}/{self.task}/{episode}/{subtask}".encode()))
            xi = np.random.uniform(0, self.noise) if subtask == 0 else current[3] if current else 0.0
            oracle = self._oracles[info["privileged/target_task"]]
            oracle.reset(None, info)
            current = (episode, subtask, oracle, xi)
            self._current[slot] = current
        oracle, xi = current[2], current[3]
        action = np.asarray(oracle.select_action(None, info), dtype=np.float64)
        if self.kind == "markov":
            action = action + np.random.normal(0, [xi, xi, xi, 3 * xi, 10 * xi], action.shape)
        return np.clip(action, -1, 1), bool(oracle.done)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        flat = tensordict.reshape(-1)
        actions, retargets = [], []
        for slot in range(flat.shape[0]):
            action, retarget = self._act(slot, flat[slot])
            actions.append(action)
            retargets.append(retarget)
        shape = tensordict.shape
        tensordict.set(dk.ACTION, torch.as_tensor(np.stack(actions), dtype=torch.float32).reshape(*shape, 5))
        tensordict.set(dk.RETARGET, torch.tensor(retargets).reshape(*shape, 1))
        return tensordict


class ActionReplayPolicy(TensorDictModuleBase):
    """Plays the recorded actions of another play dataset's train episodes, step for step, from each
    episode's own start: the arm makes play's motions where the objects are not where they were in play
    (reaches and carries past a cube, pushes into one), the (state, action) pairs that play lacks.

    Episode ``e`` replays the source's train episode number ``crc32(seed/task/e)`` modulo their count.

    Args:
        task: worlddp task name (the source's).
        seed: the collection seed.
        source: the play dataset directory whose actions are replayed.
    """

    def __init__(self, task: str, seed: int, source: str):
        super().__init__()
        from worlddp.data.dataset import PlayData  # the dataset module imports torchrl's replay buffers

        data = PlayData(source)
        if data.task != get_task(task).name:
            raise ValueError(f"replay_from={source} holds {data.task} play, not {task}: replay a {task} dataset")
        if not data.card["counts"].get("complete"):
            raise ValueError(
                f"replay_from={source} is not completely collected: finish it first (recipes/collect.py resumes), "
                "so that every episode replays the same source episode however often collection is resumed"
            )
        self.task, self.seed = data.task, int(seed)
        self._slots = data.slots("train")
        if not len(self._slots):
            raise ValueError(f"replay_from={source} has no train episode to replay")
        self._actions = data.episode_actions  # slot -> (L, 5)
        self._source_len = data.episode_len
        self.in_keys = [dk.EPISODE, dk.STEP]
        self.out_keys = [dk.ACTION, dk.RETARGET]

    def source_slot(self, episode: int) -> int:
        """The source slot episode ``episode`` replays."""
        return int(self._slots[zlib.crc32(f"{self.seed}/{self.task}/{episode}".encode()) % len(self._slots)])

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        flat = tensordict.reshape(-1)
        actions = []
        for episode, step in zip(flat[dk.EPISODE].reshape(-1).tolist(), flat[dk.STEP].reshape(-1).tolist()):
            if step >= self._source_len:
                raise ValueError(f"step {step} is past the source's {self._source_len}-step episodes")
            actions.append(self._actions(self.source_slot(episode))[step])
        shape = tensordict.shape
        tensordict.set(dk.ACTION, torch.stack(actions).float().reshape(*shape, 5))
        tensordict.set(dk.RETARGET, torch.zeros(*shape, 1, dtype=torch.bool))
        return tensordict
