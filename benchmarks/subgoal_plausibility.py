"""Whether WorldDP's first plan asks for what the arm can do: on the entity-state track, for the first plan
of some suite episodes, how far the planner's first subgoal carries a cube that the gripper has not reached,
side by side for several weights of the planner's unexplained-motion penalty (``planner.lambda_motion``).

    python benchmarks/subgoal_plausibility.py --run PIPELINE_DIR [--task cube-single] [--episodes 0:50] \
        [--lambdas 0 1 3] [OVERRIDES...]

For each weight and episode the first plan is made from the episode's start (one policy step; the same
seeding as the evaluation) and its subgoals are read back in world units. A subgoal "carries an unreached
cube" when a cube moves more than ``CARRIED`` between the plan's start and the subgoal while, at the start,
the gripper was more than ``REACHED`` from it. Printed per weight: such plans among the first subgoals, the
median cube move of the first subgoal, and the median planned end-effector distance to the cube it moves.
OVERRIDES are recipes/evaluate.py overrides (default: WorldDP with the PF, planner.optim_steps=10).
"""

from __future__ import annotations

import argparse
import statistics
from pathlib import Path

import torch
from pipeline_runs import evaluation_config

import worlddp  # noqa: F401, I001  (first: sets MUJOCO_GL before mujoco is imported)
from worlddp.eval.methods import EpisodeRerun
from worlddp.policy.grasp import graspable_entities
from worlddp.policy.keys import PLAN_START, PLANNED

CARRIED = 0.05  # m: a cube that moves more than this in a subgoal is carried
REACHED = 0.05  # m: the gripper this close to a cube (pinch point to centre) has reached it
POSITION = slice(0, 3)  # the robot's and each cube's x, y, z columns (worlddp.envs.entities)


def first_plans(cfg, episodes: range) -> list[tuple[torch.Tensor, torch.Tensor]]:
    """(start features (E, 9), subgoal features (T, E, 9)) of each episode's first plan, in world units."""
    rerun = EpisodeRerun.from_config(cfg)
    encoder = rerun.method.policy.scheduler.encoder
    if not hasattr(encoder, "scale"):
        raise SystemExit("this diagnostic reads entity states: give a pipeline run of the entity-state track")
    to_world = encoder.features
    plans = []
    for index in episodes:
        step = rerun(index, steps=1)[0]
        plans.append((to_world(step[PLAN_START]), to_world(step[PLANNED])))
    return plans


def summary(plans, cubes: list[int]) -> tuple[int, float, float]:
    """(first subgoals carrying an unreached cube, median cube move of the first subgoal, median planned
    gripper distance to the cube that moves most), metres."""
    carried, moves, gaps = 0, [], []
    for start, subgoals in plans:
        first = subgoals[0]
        move = (first[cubes, POSITION] - start[cubes, POSITION]).norm(dim=-1)  # (C,)
        reach = (start[cubes, POSITION] - start[0, POSITION]).norm(dim=-1)  # (C,)
        carried += bool(((move > CARRIED) & (reach > REACHED)).any())
        moved = int(move.argmax())
        moves.append(float(move[moved]))
        gaps.append(float((first[cubes[moved], POSITION] - first[0, POSITION]).norm()))
    return carried, statistics.median(moves), statistics.median(gaps)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", required=True, help="a pipeline directory of the entity-state track")
    parser.add_argument("--task", default="cube-single", choices=["cube-single", "cube-triple"])
    parser.add_argument("--episodes", default="0:50", help="start:stop of the suite's episodes")
    parser.add_argument("--lambdas", type=float, nargs="+", default=[0.0, 1.0, 3.0])
    parser.add_argument("overrides", nargs="*")
    args = parser.parse_args()
    torch.set_num_threads(1)
    run = Path(args.run).resolve()
    cubes = graspable_entities(args.task)  # the cubes' rows among the entity tokens
    start, stop = map(int, args.episodes.split(":"))
    print(f"{args.task}, first plans of episodes {start}..{stop - 1} ({run})")
    print("lambda_motion | first subgoals carrying an unreached cube | median cube move | median gripper-cube gap")
    for weight in args.lambdas:
        cfg = evaluation_config(
            run,
            args.task,
            # the first plan comes before any grasp: the bare hierarchical policy
            [f"planner.lambda_motion={weight}", "grasp_correction=false", *args.overrides],
        )
        plans = first_plans(cfg, range(start, stop))
        carried, move, gap = summary(plans, cubes)
        print(f"{weight:13g} | {carried:3d} / {len(plans)} | {move * 100:5.1f} cm | {gap * 100:5.1f} cm")


if __name__ == "__main__":
    main()
