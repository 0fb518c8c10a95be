"""Diffusion policies side by side on the same held-out pairs of their play: the chunk MSE of DDIM-sampled
chunks (EMA weights) over the zero chunk's, on uniform pairs (the training's validation) and on pairs that
straddle a contact with the named objects (``policy.contact_focus``'s validation).

    python benchmarks/policy_errors.py RUN [RUN ...] [--objects button_0 button_1 drawer window]

Every RUN is a ``stage=policy`` run on the same slot cache (say a DP and the same DP trained further with and
without ``policy.contact_focus``); the pairs are drawn once, with fixed seeds, from the first run's play.
"""

from __future__ import annotations

import argparse

import torch
from omegaconf import OmegaConf
from timing import print_table

import worlddp  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from worlddp.data import keys as dk
from worlddp.data.windows import fixed_batches
from worlddp.runs.builders import build_policy
from worlddp.runs.reading import load_run, run_config, same_path
from worlddp.train.policy_stage import chunk_errors, contact_focus, focus_batches
from worlddp.train.world_model_stage import open_slot_data

BATCHES = 16  # held-out batches of each kind


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+")
    parser.add_argument("--objects", nargs="+", default=["button_0", "button_1", "drawer", "window"])
    args = parser.parse_args()
    torch.set_num_threads(1)
    cfg = run_config(args.runs[0], "policy")
    data, slot_card = open_slot_data(cfg)
    horizon, size = cfg.policy.horizon, cfg.batch_size
    focus = contact_focus(OmegaConf.merge(cfg, {"policy": {"contact_focus": args.objects}}), data)
    uniform = fixed_batches(data.policy_pairs(size, data.held_out_split, horizon), seed=1, count=BATCHES)
    straddling = focus_batches(data, focus, size, horizon, count=BATCHES)
    train = fixed_batches(data.policy_pairs(size, "train", horizon), seed=1000)
    mean_chunk = torch.cat([b[dk.ACTION_CHUNK] for b in train]).mean(0)  # (H, 5): the same for every run
    rows = []
    for run in args.runs:
        other = run_config(run, "policy")
        if not same_path(other.data, cfg.data) or other.slots != cfg.slots:
            raise ValueError(f"{run} trained on {other.data} slots {other.slots}, {args.runs[0]} on another cache")
        _, policy = load_run(run, lambda c: build_policy(c, slot_card), "policy")
        policy.requires_grad_(False).eval()
        on_uniform, on_focus = chunk_errors(policy, uniform, mean_chunk), chunk_errors(policy, straddling, mean_chunk)
        rows.append([run, f"{on_uniform['ratio_to_zero']:.3f}", f"{on_focus['ratio_to_zero']:.3f}"])
    print(f"{len(uniform) * size} uniform and {len(straddling) * size} straddling held-out pairs ({args.objects})")
    print_table(["policy run", "uniform pairs: MSE / zero chunk's", "straddling a contact"], rows)


if __name__ == "__main__":
    main()
