"""The contact head at the threshold the planner reads it at (``HELD``, 0.5): over the held-out play frames
of an entity-state pipeline, per object, the share of the frames in which the gripper touches it that the
head reports touched (recall), and of the others that it reports touched (false positives).

    python benchmarks/contact_recall.py RUN [--contact CONTACT_RUN]

RUN is a state-track pipeline directory (data/, policy/, dynamics/, contact/); ``--contact`` reads another
contact run (say, one trained for more steps) on the same frames. Grasp-first ends a grasp or
reach plan when the head reports the object touched, so an object it seldom reports is reached for again.
"""

from __future__ import annotations

import argparse

import torch
from timing import print_table

import worlddp  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from worlddp.data.dataset import PlayData
from worlddp.data.entity_states import stored_features, task_layout
from worlddp.envs import get_task, keys
from worlddp.planning import PlannerConfig
from worlddp.planning.grasp_goal import HELD
from worlddp.runs.loaders import load_trained_policy, load_world_model


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run")
    parser.add_argument("--contact", help="a contact run to read instead of RUN/contact")
    args = parser.parse_args()
    run, contact = args.run, args.contact or f"{args.run}/contact"
    torch.set_num_threads(1)
    cost = load_world_model(f"{run}/dynamics", contact).latent_env(PlannerConfig()).cost
    encoder = load_trained_policy(f"{run}/policy").encoder
    data = PlayData(f"{run}/data")
    length = data.episode_len
    rows = torch.cat([torch.arange(s * length, (s + 1) * length) for s in data.slots(data.held_out_split).tolist()])
    with torch.no_grad():
        reported = cost.contact_probs(encoder(stored_features(data, task_layout(data.task), rows))) > HELD  # (R, O)
    touching = data.storage[rows][keys.CONTACT].bool()  # (R, O)
    table = []
    for i, name in enumerate(get_task(data.task).objects):
        on, off = touching[:, i], ~touching[:, i]
        recall = float(reported[on, i].float().mean()) if on.any() else float("nan")
        table.append([name, int(on.sum()), f"{recall:.2f}", f"{float(reported[off, i].float().mean()):.3f}"])
    print(f"{run} with {contact}: {len(rows)} held-out frames, threshold {HELD}")
    print_table(["object", "frames touching", "recall", "false positives"], table)


if __name__ == "__main__":
    main()
