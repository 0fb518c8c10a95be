"""Planner-sized rollouts of the slot CDiT: 600 candidates x 3 steps at the paper's sizes, side by side.

    python benchmarks/dynamics.py [--candidates 600] [--steps 3] [--repeats 5] [--threads 1]

Prints milliseconds per rollout call (median of ``repeats``) for cube-single (3 slots x 64) and
cube-triple (5 slots x 128), depth 12, 4 heads, MLP ratio 2, one history frame, and the ratio between them.
"""

from __future__ import annotations

import argparse

import torch
from timing import median_seconds

from worlddp.modules.dynamics import CDiT, CDiTConfig

SIZES = {"cube-single": (3, 64), "cube-triple": (5, 128)}


def time_rollout(num_slots: int, slot_dim: int, candidates: int, steps: int, repeats: int) -> float:
    model = CDiT(CDiTConfig(num_slots=num_slots, slot_dim=slot_dim)).eval()
    history = torch.randn(candidates, 1, num_slots, slot_dim)
    latents, gaps = torch.randn(candidates, steps, 32), torch.full((candidates, steps), 25.0)
    with torch.inference_mode():
        model.rollout(history, latents, gaps)  # warm-up
        return 1e3 * median_seconds(lambda: model.rollout(history, latents, gaps), repeats)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--candidates", type=int, default=600)
    parser.add_argument("--steps", type=int, default=3)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    results = {task: time_rollout(*size, args.candidates, args.steps, args.repeats) for task, size in SIZES.items()}
    print(
        f"| task | slots x dim | ms per rollout ({args.candidates} candidates x {args.steps} steps, {args.threads} "
        "thread) |"
    )
    print("|---|---|---|")
    for task, ms in results.items():
        n, d = SIZES[task]
        print(f"| {task} | {n} x {d} | {ms:.0f} |")
    print(f"cube-triple / cube-single: {results['cube-triple'] / results['cube-single']:.2f}x")


if __name__ == "__main__":
    main()
