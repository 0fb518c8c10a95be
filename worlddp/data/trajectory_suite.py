"""Trajectory suites, the paper's test protocol: held-out oracle play episodes, start = one of their
frames, goal = the simulator state ``offset`` steps later (arm included, as it was).

The play episodes are simulated here (state pass only, no rendering) with a collection seed that no
training collection uses (``TRAJECTORY_PLAY_SEED``; the manifest records it and ``check_held_out``
refuses a suite whose seed a training dataset shares). One episode is taken from each play episode, at
a start drawn among the frames whose pair is valid for the task:

* every task: the start does not already satisfy the goal (paper criterion);
* scene-direct: exactly one object differs between start and goal (a button state, or the drawer or
  the window moved by more than its success tolerance);
* scene-composite: the drawer or the window moves although its button has it locked at the start.

``offset`` per task is ours (``TRAJECTORY_OFFSET``): a reading of the DINO-WM budgets of the paper's
appendix (4 chunks of 25 steps for cube-single and scene-direct, 12 for cube-triple, 8 for
scene-composite); an episode's budget is twice its suite's offset (``worlddp.eval.methods.episode_budget``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.envs.utils import step_mdp

from worlddp.data.keys import ACTION
from worlddp.data.play_env import PlayEnv
from worlddp.data.play_policy import OraclePlayPolicy
from worlddp.envs.episodes import DRAWER_BUTTON, WINDOW_BUTTON, Episode
from worlddp.envs.state import ObjectState, SimState
from worlddp.envs.success import DRAWER_TOLERANCE, PAPER_WINDOW_TOLERANCE
from worlddp.envs.suites import EpisodeSuite, ManifestError, task_rng
from worlddp.envs.tasks import TaskSpec, get_task

TRAJECTORY_PLAY_SEED = 10_007  # collection seed of the suites' play episodes (training data: seed 0 by default)
TRAJECTORY_OFFSET = {"cube-single": 100, "cube-triple": 300, "scene-direct": 100, "scene-composite": 200}
MAX_PLAY_EPISODES_PER_EPISODE = 20  # play episodes tried per suite episode before giving up


def changed_objects(start: ObjectState, goal: ObjectState) -> list[str]:
    """The scene's scored objects that differ between two states, by the success tolerances."""
    changed = [f"button_{i}" for i in range(2) if start.button_states[i] != goal.button_states[i]]
    if abs(start.drawer_pos - goal.drawer_pos) > DRAWER_TOLERANCE:
        changed.append("drawer")
    if abs(start.window_pos - goal.window_pos) > PAPER_WINDOW_TOLERANCE:
        changed.append("window")
    return changed


def pair_category(spec: TaskSpec, start: ObjectState, goal: ObjectState) -> tuple[bool, str | None]:
    """(is the (start, goal) pair a valid episode of ``spec``, its category)."""
    if spec.success(start, goal).success:
        return False, None
    if spec.name == "scene-direct":
        changed = changed_objects(start, goal)
        if len(changed) != 1:
            return False, None
        return True, "button" if changed[0].startswith("button") else changed[0]
    if spec.name == "scene-composite":
        for category, button in (("drawer", DRAWER_BUTTON), ("window", WINDOW_BUTTON)):
            if category in changed_objects(start, goal) and start.button_states[button] == 0:
                return True, category
        return False, None
    return True, None


def _play_states(env: PlayEnv, policy: OraclePlayPolicy) -> tuple[list[SimState], list[ObjectState], torch.Tensor]:
    """Every state of the env's next play episode (episode_len + 1 of them, the first at reset) and the
    actions (episode_len, 5) between them."""
    td: TensorDictBase = env.reset()
    states, objects, actions = [env.sim.get_state()], [env.sim.object_state()], []
    for _ in range(env.episode_len):
        td = policy(td)
        actions.append(td[ACTION].clone())
        td = step_mdp(env.step(td), exclude_action=False)
        states.append(env.sim.get_state())
        objects.append(env.sim.object_state())
    return states, objects, torch.stack(actions)


def trajectory_suite(
    task: str,
    num_episodes: int = 50,
    offset: int | None = None,
    play_seed: int = TRAJECTORY_PLAY_SEED,
    seed: int = 0,
    oracle: str = "plan",
    noise: float = 0.1,
) -> EpisodeSuite:
    """``num_episodes`` (frame, frame ``offset`` later) episodes of ``task`` from held-out play episodes
    (collection seed ``play_seed``), start frames drawn with ``seed``."""
    spec = get_task(task)
    offset = TRAJECTORY_OFFSET[spec.name] if offset is None else int(offset)
    if num_episodes < 1 or offset < 1:
        raise ValueError(f"num_episodes={num_episodes} and offset={offset} must be >= 1")
    tries = num_episodes * MAX_PLAY_EPISODES_PER_EPISODE
    env = PlayEnv(spec.name, list(range(tries)), episode_len=2 * offset, seed=play_seed)
    policy = OraclePlayPolicy(spec.name, play_seed, oracle, noise)
    rng = task_rng(spec.name, seed)
    episodes, used = [], []
    try:
        for play_episode in range(tries):
            if len(episodes) == num_episodes:
                break
            states, objects, _ = _play_states(env, policy)
            valid = [(t, pair_category(spec, objects[t], objects[t + offset])) for t in range(len(states) - offset)]
            valid = [(t, category) for t, (ok, category) in valid if ok]
            if not valid:
                continue
            t, category = valid[int(rng.integers(len(valid)))]
            episodes.append(Episode(states[t], states[t + offset], category))
            used.append({"play_episode": play_episode, "start_step": t})
    finally:
        env.close()
    if len(episodes) < num_episodes:
        raise RuntimeError(
            f"{spec.name}: only {len(episodes)} of {num_episodes} valid trajectory episodes in {tries} play episodes"
        )
    provenance = {
        "kind": "trajectory",
        "play_seed": play_seed,
        "oracle": oracle,
        "noise": noise,
        "offset": offset,
        "episodes": used,
    }
    return EpisodeSuite(task=spec.name, seed=seed, episodes=episodes, provenance=provenance)


def replay_play_frames(suite: EpisodeSuite, steps: Sequence[int]) -> list[tuple[list[SimState], torch.Tensor]]:
    """For each episode of a trajectory suite, re-simulated from its provenance: the states of its held-out
    play episode ``steps`` env steps after the start frame (0: the start; the suite's offset: the goal) and
    the oracle's actions (max(steps), 5) from the start frame on."""
    provenance = suite.provenance or {}
    if provenance.get("kind") != "trajectory":
        raise ManifestError(
            f"only a trajectory suite's episodes come from play episodes that can be replayed; this one is "
            f"{suite.kind!r}: make one with recipes/make_suite.py suite=trajectory"
        )
    offset, used = int(provenance["offset"]), provenance["episodes"][: len(suite)]
    steps = [int(s) for s in steps]
    if not steps or min(steps) < 0 or max(steps) > offset:
        raise ValueError(f"steps={steps} must lie in 0..{offset} (the suite's offset)")
    spec = get_task(suite.task)
    env = PlayEnv(spec.name, [u["play_episode"] for u in used], episode_len=2 * offset, seed=provenance["play_seed"])
    policy = OraclePlayPolicy(spec.name, provenance["play_seed"], provenance["oracle"], provenance["noise"])
    frames = []
    try:
        for index, (episode, u) in enumerate(zip(suite.episodes, used)):
            states, _, actions = _play_states(env, policy)
            t = u["start_step"]
            if not np.allclose(states[t].qpos, episode.start.qpos, atol=1e-5):
                raise RuntimeError(
                    f"episode {index}: re-simulating play episode {u['play_episode']} does not reproduce the suite's "
                    "start frame (the suite was made by other code or on another MuJoCo): make the suite again"
                )
            frames.append(([states[t + s] for s in steps], actions[t : t + max(steps)]))
    finally:
        env.close()
    return frames


def check_held_out(suite: EpisodeSuite, collection: dict, dataset: str) -> None:
    """Refuse a trajectory suite whose play episodes a training dataset (its card's ``collection``) shares."""
    provenance = suite.provenance or {}
    if provenance.get("kind") != "trajectory":
        return
    same = (
        collection.get("seed") == provenance["play_seed"] and collection.get("oracle", "plan") == provenance["oracle"]
    )
    if same:
        raise ManifestError(
            f"the trajectory suite's play episodes (seed {provenance['play_seed']}) are the training data's: "
            f"{dataset} was collected "
            f"with seed {collection.get('seed')}; collect training data with another seed or make the suite with "
            "another play_seed"
        )
