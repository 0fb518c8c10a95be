"""How well the diffusion policy reaches a goal ``offset`` steps ahead, side by side: the real frame of a
held-out play episode, and the world model's imagination of it (its one-move prediction from the start
slots over the oracle's own actions in between, what a WorldDP subgoal is made of).

    python benchmarks/tracking.py --policy RUN --dynamics RUN [--offset 33] [--pairs 8] [--replan-every 10]

For each pair the DP is put at the start state, tracks the goal for ``offset`` steps closed loop, and the
distance (mean squared, over every slot) of its final observation to the *real* goal frame is divided by
that of the start. Prints the median ratio per kind of goal (0: reached; 1: no closer).
"""

from __future__ import annotations

import argparse
import statistics

import numpy as np
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModuleBase
from timing import print_table
from torchrl.data import Unbounded
from torchrl.envs import TensorDictPrimer

import worlddp  # noqa: F401, I001  (first: sets MUJOCO_GL before torchrl's env stack imports mujoco)
from worlddp.data.dataset import PlayData
from worlddp.data.play_suite import play_suite
from worlddp.data.storage import STATES
from worlddp.envs import keys, make_env
from worlddp.modules.state_encoders import encoder_keys
from worlddp.policy import ChunkExecutor
from worlddp.policy.keys import SUBGOAL
from worlddp.runs.loaders import load_trained_policy, load_world_model


class FixedGoal(TensorDictModuleBase):
    """The executor tracking ``goal`` (N, d), written at ``SUBGOAL`` before each step."""

    def __init__(self, executor: ChunkExecutor, goal: torch.Tensor):
        super().__init__()
        self.executor, self.goal = executor, goal
        self.in_keys, self.out_keys = executor.in_keys, executor.out_keys

    def forward(self, tensordict):
        tensordict.set(SUBGOAL, self.goal)
        return self.executor(tensordict)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--policy", required=True)
    parser.add_argument("--dynamics", required=True)
    parser.add_argument("--offset", type=int, default=33)
    parser.add_argument("--pairs", type=int, default=8)
    parser.add_argument("--replan-every", type=int, default=10)
    args = parser.parse_args()
    torch.set_num_threads(1)
    trained, wm = load_trained_policy(args.policy), load_world_model(args.dynamics)
    suite = play_suite(wm.data, offset=args.offset, num_episodes=args.pairs, seed=1)
    columns = TensorDict.load_memmap(PlayData(wm.data).root / STATES)
    qpos, actions = columns[keys.QPOS].numpy(), columns["action"].float()
    executor = ChunkExecutor(trained.policy, trained.encoder, replan_every=args.replan_every, goal_key=SUBGOAL)
    render = trained.image_size is not None  # entity states: nothing rendered
    env = make_env(
        wm.task,
        image_size=trained.image_size or 64,
        look=trained.look or "fast",
        episodes=suite,
        budget=args.offset,
        render_masks=False,
        render=render,
        seed=0,
    )
    observation_key, goal_key = encoder_keys(trained.encoder)
    env.append_transform(executor.primer())
    env.append_transform(TensorDictPrimer({SUBGOAL: Unbounded(trained.encoder.slot_shape)}, default_value=0.0))
    ratios = {"real frame": [], "world model's imagination of it": []}
    for index, episode in enumerate(suite.episodes):
        row = int(np.abs(qpos - episode.start.qpos.astype(np.float32)).sum(1).argmin())  # the stored start frame
        chunk = actions[row : row + args.offset][None]  # (1, offset, 5): the oracle's actions to the goal
        for kind in ratios:
            start = env.reset()
            with torch.no_grad():
                slots, real = trained.encoder(start[observation_key][None]), trained.encoder(start[goal_key][None])
                latent = wm.model.encoder(chunk, torch.tensor([args.offset]))
                imagined = wm.model.dynamics.rollout(
                    slots[:, None], latent[:, None], torch.tensor([[float(args.offset)]])
                )[:, 0]
            if hasattr(trained.encoder, "project"):  # as the hierarchical policy hands subgoals over
                imagined = trained.encoder.project(imagined)
            goal = real if kind == "real frame" else imagined
            torch.manual_seed(index)
            rollout = env.rollout(args.offset, FixedGoal(executor, goal[0]), tensordict=start, auto_reset=False)
            with torch.no_grad():
                final = trained.encoder(rollout[-1]["next", observation_key][None])
            ratios[kind].append(float((final - real).pow(2).mean() / (slots - real).pow(2).mean()))
    env.close()
    print(
        f"{wm.task}: DP {args.policy}, world model {args.dynamics}, {args.pairs} held-out pairs {args.offset} steps "
        "apart"
    )
    print_table(
        ["the DP tracks", "final / start distance to the real goal frame (median)", "per pair"],
        [[kind, f"{statistics.median(v):.2f}", " ".join(f"{x:.2f}" for x in v)] for kind, v in ratios.items()],
    )


if __name__ == "__main__":
    main()
