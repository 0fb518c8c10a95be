"""Training throughput of one process vs two DDP processes (torchrun, gloo) on the same machine, side by side.

    python benchmarks/distributed.py --data DIR/data --slots oce-XXXX [--steps 200] [--batch 64] [--device cuda]

Runs ``recipes/train.py stage=dynamics`` (the tiny experiment's world model) for ``steps`` and for
``steps / 4`` optimiser steps in each setting and prints the steady-state optimiser steps per second
(the difference of the two wall times, so start-up and compilation-free warm-up cancel), with the same
global batch: one process with 2 torch threads, or two ranks with 1 thread each (``--device cuda``: one
GPU, or two ranks on two GPUs with NCCL).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TINY = [
    "stage=dynamics",
    "dynamics.window=100",
    "action_encoder.hidden=64",
    "action_encoder.depth=2",
    "action_encoder.heads=2",
    "train.eval_every=0",
    "train.ckpt_every=100000",
    "logger.backend=none",
]


def wall(command: list[str]) -> float:
    began = time.perf_counter()
    subprocess.run(command, cwd=ROOT, check=True, capture_output=True)
    return time.perf_counter() - began


def steps_per_second(launcher: list[str], args: list[str], steps: int) -> float:
    with tempfile.TemporaryDirectory() as tmp:
        short = wall([*launcher, *args, f"train.steps={steps // 4}", f"hydra.run.dir={tmp}/short"])
        full = wall([*launcher, *args, f"train.steps={steps}", f"hydra.run.dir={tmp}/full"])
    return (steps - steps // 4) / (full - short)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", required=True)
    parser.add_argument("--slots", required=True)
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--batch", type=int, default=64)
    parser.add_argument("--device", default="cpu", choices=["cpu", "cuda"])
    args = parser.parse_args()
    common = [
        *TINY,
        f"data={args.data}",
        f"slots={args.slots}",
        f"batch_size={args.batch}",
        f"train.device={args.device}",
    ]
    recipe = str(ROOT / "recipes" / "train.py")
    one = steps_per_second([sys.executable, recipe], [*common, "threads=2"], args.steps)
    two = steps_per_second(
        [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node=2", recipe],
        [*common, "threads=1"],
        args.steps,
    )
    print(f"| setting (global batch {args.batch}) | optimiser steps / s |")
    print("|---|---|")
    gpu = args.device == "cuda"
    print(f"| 1 process, {'1 GPU' if gpu else '2 threads'} | {one:.2f} |")
    print(f"| 2 DDP processes ({'NCCL), 1 GPU' if gpu else 'gloo), 1 thread'} each | {two:.2f} |")
    print(f"| ratio 2 processes / 1 | {two / one:.2f}x |")


if __name__ == "__main__":
    main()
