"""How often a world model's plans buy an imagined carry that the simulator does not give: on a plans
dataset (``recipes/collect.py oracle=planner``, whose episodes play the real chunks behind each plan), each
plan's first move is imagined by a world model from the frame the plan was made at and set beside what
was recorded. A phantom carry is a first move imagined to carry a cube more than 5 cm that leaves it within
1 cm; the rows split plans by their place in the episode and by whether the gripper touched an object
when the plan was made.

    python benchmarks/plan_phantoms.py --plans DIR [--dynamics RUN/dynamics] [--split all|train|val]

``--dynamics``: the world model that imagines (default: the one that made the plans, from the dataset's
card), e.g. a member trained on the plans' train split, scored on the val split it has not seen.
"""

from __future__ import annotations

import argparse

import torch
from timing import print_table

from worlddp.data.dataset import PlayData
from worlddp.eval.phantoms import CARRIED, STILL, plan_first_moves, plans_of
from worlddp.runs.loaders import load_world_model


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--plans", required=True, help="an oracle=planner play dataset")
    parser.add_argument("--dynamics", default=None, help="the world model that imagines (default: the planner's)")
    parser.add_argument("--split", default="all", choices=["all", "train", "val"])
    args = parser.parse_args()
    torch.set_num_threads(1)
    data = PlayData(args.plans)
    plans_of(data)  # refuses play that is not a world model's plans
    dynamics = args.dynamics or data.card["collection"]["planner_from"]["dynamics_run"]
    moves = plan_first_moves(data, load_world_model(dynamics), args.split)
    rows = []
    for plan in moves.plan.unique().tolist():
        for contact, start in ((False, "free"), (True, "in contact")):
            mine = (moves.plan == plan) & (moves.start_contact == contact)
            if not mine.any():
                continue
            rows.append(
                [
                    plan + 1,
                    start,
                    int(mine.sum()),
                    f"{int(moves.phantom[mine].sum())} of {int(mine.sum())}",
                    f"{100 * moves.imagined[mine].median():.1f} / {100 * moves.real[mine].median():.1f}",
                ]
            )
    print(f"{args.plans} ({args.split}, {len(data.slots(args.split))} episodes), imagined by {dynamics}")
    print_table(
        [
            "plan",
            "start",
            "plans",
            f"phantom first moves (imagined > {100 * CARRIED:.0f} cm, real < {100 * STILL:.0f} cm)",
            "cube move in the first move (cm, median), imagined / real",
        ],
        rows,
    )


if __name__ == "__main__":
    main()
