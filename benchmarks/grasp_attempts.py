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

import worlddp  # noqa: F401, I001  (first: sets MUJOCO_GL before mujoco is imported)
from worlddp.envs import keys
from worlddp.eval.grasps import HIGH, NEAR, attempt_steps, grasp_diagnostics, summarise_grasps
from worlddp.eval.methods import EpisodeRerun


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
    rerun = EpisodeRerun.from_config(cfg)
    start, stop = map(int, args.episodes.split(":"))
    records = []
    for index in range(start, stop):
        episode = rerun(index)
        record = grasp_diagnostics(episode, args.task)
        for t, (horizontal, height) in zip(attempt_steps(episode).tolist(), record["grasp_attempt_offsets"]):
            print(f"episode {index:2d} step {t:3d}: {horizontal * 100:5.1f} cm aside, {height * 100:5.1f} cm above")
        print(f"episode {index:2d}: success {bool(episode['next', keys.SUCCESS][-1])}")
        records.append(record)
    totals = summarise_grasps(records)
    distances = [horizontal for r in records for horizontal, _ in r["grasp_attempt_offsets"]]
    median = statistics.median(distances) * 100 if distances else float("nan")
    print(
        f"{totals['grasp_attempts']} attempts, {totals['grasp_attempts_near']} within {NEAR * 100:.0f} cm of a cube "
        f"horizontally, {totals['grasp_attempts_near_high']} of those {HIGH * 100:.0f} cm or more above its centre; "
        f"median horizontal distance {median:.1f} cm"
    )


if __name__ == "__main__":
    main()
