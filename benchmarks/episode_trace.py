"""One WorldDP episode on the entity-state track, step by step: the end effector, the gripper, its distance
to an object's reach position, the scored objects' states, contact and the action, and each plan's subgoals
in world units (the episode re-run alone, seeded as recipes/evaluate.py seeds it).

    python benchmarks/episode_trace.py --episode 2 --object 3 [--every 3] task=scene-direct suite=SUITE.json \
        policy_run=RUN/policy dynamics_run=RUN/dynamics contact_run=RUN/contact method=worlddp planner=pf \
        planner.optim_steps=10 [hold_at_goal=true]

``--object`` is an object index (scene: 0 cube, 1 button 0, 2 button 1, 3 drawer, 4 window).
"""

from __future__ import annotations

import argparse

import torch

import worlddp  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from worlddp.data.entity_states import task_layout
from worlddp.envs import keys
from worlddp.eval.methods import EpisodeRerun
from worlddp.pipeline.dry_run import composed
from worlddp.planning.grasp_goal import GraspGoal
from worlddp.policy.keys import HOLDING, PLAN_LENGTH, PLAN_SECONDS, PLANNED, SUBGOAL_STEPS
from worlddp.runs.loaders import load_trained_policy


def rounded(values: torch.Tensor, digits: int = 3) -> list[float]:
    return [round(v, digits) for v in values.tolist()]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episode", type=int, required=True)
    parser.add_argument("--object", type=int, required=True)
    parser.add_argument("--every", type=int, default=3, help="print every N-th step")
    args, overrides = parser.parse_known_args()
    cfg = composed("evaluate", overrides)
    torch.set_num_threads(cfg.threads)
    encoder = load_trained_policy(cfg.policy_run).encoder
    reach = GraspGoal(encoder, task_layout(cfg.task))
    episode = EpisodeRerun.from_config(cfg)(args.episode)
    raw = episode[keys.ENTITY_STATE]  # (T, E, 9)
    wanted = reach.reach_positions(raw)[:, args.object]  # (T, 3)
    holding = episode.get(HOLDING, torch.zeros(len(raw), 1, dtype=torch.bool))
    for t in range(0, len(raw), args.every):
        gap = float((raw[t, 0, :3] - wanted[t]).norm())
        print(
            t, "ee", rounded(raw[t, 0, :3]), f"grip {float(raw[t, 0, 5]):.2f}", f"gap {gap:.3f}",
            "objects", rounded(raw[t, 3:, 0]), "touch", episode[keys.CONTACT][t].int().tolist(),
            "plan" if episode[PLAN_SECONDS][t, 0] > 0 else "", "hold" if holding[t].item() else "",
            "action", rounded(episode["action"][t], 2),
        )  # fmt: skip
    for t in (episode[PLAN_SECONDS][:, 0] > 0).nonzero().flatten().tolist():
        length, steps = int(episode[PLAN_LENGTH][t]), int(episode[SUBGOAL_STEPS][t])
        for k, subgoal in enumerate(encoder.features(episode[PLANNED][t][:length])):  # (N, 9) in world units
            print("plan", t, f"every {steps}", "subgoal", k, "ee", rounded(subgoal[0, :3]),
                  f"grip {float(subgoal[0, 5]):.2f}", "objects", rounded(subgoal[3:, 0]))  # fmt: skip


if __name__ == "__main__":
    main()
