"""Where a method's grasps close: at each grasp attempt (the executed action starts closing an open gripper)
of some suite episodes, the pinch point's horizontal distance to the nearest cube's centre and its height
above it, one line per attempt, then how many attempts were near a cube and how many of those closed high.

    python benchmarks/grasp_attempts.py --run PIPELINE_DIR [--task cube-single] [--episodes 3:13] [OVERRIDES...]

OVERRIDES are recipes/evaluate.py overrides (default: WorldDP with the PF, planner.optim_steps=10, as the
state experiments evaluate it). The episodes run one after another in this process, with the harness's
seeding, so each is the episode the evaluation runs.
"""

from __future__ import annotations

import argparse
import statistics
from pathlib import Path

import torch
from pipeline_runs import evaluation_config
from tensordict.nn import TensorDictSequential

import worlddp  # noqa: F401, I001  (first: sets MUJOCO_GL before mujoco is imported)
from worlddp.envs import keys
from worlddp.eval.grasps import HIGH, NEAR
from worlddp.eval.harness import EpisodeSeeding, _EnvFactory
from worlddp.eval.methods import build_method, episode_budget, episode_suite


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", required=True, help="a pipeline directory (suites/, policy/, dynamics/, contact/)")
    parser.add_argument("--task", default="cube-single")
    parser.add_argument("--episodes", default="0:10", help="start:stop of the suite's episodes")
    parser.add_argument("overrides", nargs="*")
    args = parser.parse_args()
    torch.set_num_threads(1)
    run = Path(args.run).resolve()
    cfg = evaluation_config(run, args.task, args.overrides)
    method, suite = build_method(cfg), episode_suite(cfg, cfg.task)
    budget = episode_budget(cfg, suite)
    policy = TensorDictSequential(EpisodeSeeding(cfg.seed), method.policy)
    start, stop = map(int, args.episodes.split(":"))
    attempts = []  # (horizontal distance, height above the cube's centre), metres
    for index in range(start, stop):
        env = _EnvFactory(method, suite, budget, index, len(suite), cfg.seed)()
        with torch.no_grad():
            episode = env.rollout(budget, policy, break_when_any_done=False)
        env.close()
        closing = (episode["action"][:, 4] > 0.2) & (episode[keys.GRIPPER_STATE][:, 0] < 0.5)
        began = closing & ~torch.cat([closing.new_zeros(1), closing[:-1]])
        for t in began.nonzero().squeeze(-1).tolist():
            offset = episode[keys.CUBE_POS][t] - episode[keys.EE_POS][t]  # (C, 3)
            nearest = int(offset[:, :2].norm(dim=-1).argmin())
            horizontal, height = float(offset[nearest, :2].norm()), float(-offset[nearest, 2])
            attempts.append((horizontal, height))
            print(f"episode {index:2d} step {t:3d}: {horizontal * 100:5.1f} cm aside, {height * 100:5.1f} cm above")
        print(f"episode {index:2d}: success {bool(episode['next', keys.SUCCESS][-1])}")
    near = [height for horizontal, height in attempts if horizontal <= NEAR]
    median = statistics.median(h for h, _ in attempts) * 100 if attempts else float("nan")
    print(
        f"{len(attempts)} attempts, {len(near)} within {NEAR * 100:.0f} cm of a cube horizontally, "
        f"{sum(h >= HIGH for h in near)} of those {HIGH * 100:.0f} cm or more above its centre; "
        f"median horizontal distance {median:.1f} cm"
    )


if __name__ == "__main__":
    main()
