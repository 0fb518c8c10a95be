"""Diffusion-policy latency per action chunk at the paper's size (depth 8, 4 heads, hidden 256, 40-step
chunks), DDIM with 10 steps (and the 100-step DDPM count for comparison), batch 1, side by side for the
three tasks' slot sizes.

    python benchmarks/policy.py [--threads 1] [--repeats 5] [--compile] [--device cuda]

Prints milliseconds per chunk (median of ``repeats``, EMA weights, random initialisation: the time does
not depend on the weights) and the DDIM-100 / DDIM-10 ratio; ``--compile`` adds DDIM-10 with the denoiser
under ``torch.compile`` (``compile=true`` of recipes/evaluate.py) and its ratio to eager.
"""

from __future__ import annotations

import argparse

import torch
from timing import device_label, median_seconds

from worlddp.modules.diffusion import DiffusionPolicy, DiffusionPolicyConfig

SLOTS = {"cube-single": (3, 64), "cube-triple": (5, 128), "scene": (7, 1024)}


def ms_per_chunk(num_slots: int, slot_dim: int, steps: int, repeats: int, device: str, compile: bool = False) -> float:
    policy = (
        DiffusionPolicy(DiffusionPolicyConfig(num_slots=num_slots, slot_dim=slot_dim))
        .eval()
        .compile_denoiser(compile)
        .to(device)
    )
    context = torch.randn(1, policy.cfg.context_dim, device=device)
    policy.sample(context, steps)  # warm-up
    return 1e3 * median_seconds(lambda: policy.sample(context, steps), repeats)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--compile", action="store_true", help="also time DDIM-10 with the denoiser compiled")
    parser.add_argument("--device", default="cpu", help="cpu or cuda")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    device = args.device
    extra = " DDIM-10 compiled ms | compiled / eager |" if args.compile else ""
    print(
        f"| task | slots x dim | DDIM-10 ms / chunk | 100 steps ms / chunk | ratio |{extra}   "
        f"({device_label(device, args.threads)}, batch 1)"
    )
    print("|---|---|---|---|---|" + ("---|---|" if args.compile else ""))
    for task, (n, d) in SLOTS.items():
        fast, slow = (
            ms_per_chunk(n, d, 10, args.repeats, device),
            ms_per_chunk(n, d, 100, max(1, args.repeats // 2), device),
        )
        row = f"| {task} | {n} x {d} | {fast:.0f} | {slow:.0f} | {slow / fast:.1f}x |"
        if args.compile:
            compiled = ms_per_chunk(n, d, 10, args.repeats, device, compile=True)
            row += f" {compiled:.0f} | {compiled / fast:.2f}x |"
        print(row)


if __name__ == "__main__":
    main()
