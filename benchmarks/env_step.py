"""Time ``reset`` and ``step`` of the task envs with rendering, at two sizes and both looks, side by side.

    python benchmarks/env_step.py [--tasks cube-single scene-direct] [--steps 20] [--sizes 64 224]

Prints milliseconds per call (median over the timed calls) and the faithful/fast ratio measured in the
same run. A step renders the RGB frame and the entity masks; a reset renders the goal too.
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

import worlddp  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from worlddp.envs import LOOKS, make_env


def time_env(task: str, size: int, look: str, steps: int, resets: int) -> tuple[float, float]:
    env = make_env(task, image_size=size, look=look, seed=0)
    td = env.reset()  # builds the renderer
    reset_ms = []
    for _ in range(resets):
        start = time.perf_counter()
        td = env.reset()
        reset_ms.append(1e3 * (time.perf_counter() - start))
    step_ms = []
    for _ in range(steps):
        td["action"] = env.action_spec.rand()
        start = time.perf_counter()
        td = env.step_and_maybe_reset(td)[1]
        step_ms.append(1e3 * (time.perf_counter() - start))
    env.close()
    return statistics.median(reset_ms), statistics.median(step_ms)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", nargs="+", default=["cube-single", "scene-direct"])
    parser.add_argument("--sizes", nargs="+", type=int, default=[64, 224])
    parser.add_argument("--steps", type=int, default=20)
    parser.add_argument("--resets", type=int, default=3)
    args = parser.parse_args()
    torch.set_num_threads(1)
    print("| task | size | look | reset ms | step ms | step faithful/fast |")
    print("|---|---|---|---|---|---|")
    for task in args.tasks:
        for size in args.sizes:
            results = {look: time_env(task, size, look, args.steps, args.resets) for look in LOOKS}
            ratio = results["faithful"][1] / results["fast"][1]
            for look in LOOKS:
                reset_ms, step_ms = results[look]
                shown = f"{ratio:.1f}x" if look == "faithful" else ""
                print(f"| {task} | {size} | {look} | {reset_ms:.0f} | {step_ms:.0f} | {shown} |", flush=True)


if __name__ == "__main__":
    main()
