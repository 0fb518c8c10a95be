"""Where grasp-first's reaches on the scene end: WorldDP episodes re-run one by one (the same seeds as
recipes/evaluate.py's), and for each, over the steps of its reach plans, how near the end effector comes to
the reach state's position, in how many steps the gripper really touches the object to reach, and in how
many of those the contact head sees it touched (at ``HELD``, read from the episode's observed entities).

    python benchmarks/reach_attempts.py --episodes 1,2,3 task=scene-direct suite=SUITE.json policy_run=RUN/policy \
        dynamics_run=RUN/dynamics contact_run=RUN/contact method=worlddp planner=pf planner.optim_steps=10 \
        leave_placed=true grasp_first=true

The arguments after ``--episodes`` are recipes/evaluate.py's. A reach that comes near and touches, and
still runs on, is lost at its end condition (the contact head, read at the end of a subgoal); one that
never comes near is lost in the plan or its tracking; one whose touches the head does not see is lost at
the head.
"""

from __future__ import annotations

import argparse

import torch
from timing import print_table

import worlddp  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from worlddp.data.entity_states import task_layout
from worlddp.envs import keys
from worlddp.eval.methods import EpisodeRerun
from worlddp.pipeline.dry_run import composed
from worlddp.planning import PlannerConfig
from worlddp.planning.grasp_goal import HELD, REACHED, GraspGoal, is_grasp_plan
from worlddp.policy.keys import CHOSEN, PLAN_SECONDS, TARGET
from worlddp.runs.loaders import load_trained_policy, load_world_model


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", required=True, help="suite indices, comma-separated")
    args, overrides = parser.parse_known_args()
    cfg = composed("evaluate", overrides)
    torch.set_num_threads(cfg.threads)
    rerun = EpisodeRerun.from_config(cfg)
    cost = load_world_model(cfg.dynamics_run, cfg.contact_run).latent_env(PlannerConfig()).cost
    encoder = load_trained_policy(cfg.policy_run).encoder
    reach = GraspGoal(encoder, task_layout(cfg.task))
    rows = []
    for index in (int(i) for i in args.episodes.split(",")):
        episode = rerun(index)
        raw = episode[keys.ENTITY_STATE]  # (T, E, 9)
        chosen = episode[CHOSEN][:, 0]  # (T,)
        steps = torch.arange(len(chosen))
        wanted = reach.reach_positions(raw)[steps, chosen]  # (T, 3)
        gap = (raw[:, 0, :3] - wanted).norm(dim=-1)  # (T,)
        reaching = is_grasp_plan(episode[TARGET])  # (T,)
        touching = episode[keys.CONTACT][steps, chosen]  # (T,)
        with torch.no_grad():
            seen = cost.contact_probs(encoder(raw))[steps, chosen] > HELD  # (T,)
        plans = episode[PLAN_SECONDS][:, 0] > 0
        rows.append(
            [
                index,
                rerun.suite[index].category,
                bool(episode[-1]["next", keys.SUCCESS]),
                f"{int((plans & reaching).sum())} / {int(plans.sum())}",
                int(reaching.sum()),
                f"{float(gap[reaching].min()) if reaching.any() else float('nan'):.3f}",
                int((reaching & (gap < REACHED)).sum()),
                int((reaching & touching).sum()),
                int((reaching & touching & seen).sum()),
                int((reaching & ~touching & seen).sum()),
                int(touching.sum()),
            ]
        )
        print(rows[-1], flush=True)
    print_table(
        [
            "episode",
            "category",
            "success",
            "reach plans / plans",
            "reach steps",
            "nearest (m)",
            f"steps within {REACHED} m",
            "reach steps touching",
            "of them seen by the head",
            "reach steps seen, not touching",
            "steps touching",
        ],
        rows,
    )


if __name__ == "__main__":
    main()
