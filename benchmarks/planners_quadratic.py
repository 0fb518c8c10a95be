"""The planners' defaults on a plain problem, side by side with TorchRL's: x <- x + a, reward -||x - target||^2
(``worlddp.planning.toy.QuadraticModelEnv``), T=4, L=5, Q=100, M=10, 10 receding-horizon steps from 0 to
(3, -2). Prints the mean final ||x - target||^2 over ``--seeds`` seeds and its ratio to TorchRL's CEM.

    python benchmarks/planners_quadratic.py [--seeds 10]
"""

from __future__ import annotations

import argparse
import statistics

import torch
from timing import print_table
from torchrl.modules import CEMPlanner as TorchRLCEM

from worlddp.planning import CEMPlanner, MPPIPlanner, ParticleFilterPlanner
from worlddp.planning.toy import QuadraticModelEnv

BUDGET = dict(planning_horizon=4, optim_steps=5, num_candidates=100, top_k=10)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--seeds", type=int, default=10)
    args = parser.parse_args()
    torch.set_num_threads(1)
    env = QuadraticModelEnv(torch.tensor([3.0, -2.0]))
    planners = {
        "TorchRL CEMPlanner": TorchRLCEM(env, **BUDGET),
        "CEMPlanner (ours)": CEMPlanner(env, **BUDGET),
        "ParticleFilterPlanner, defaults (sigma 1, anneal 0.1)": ParticleFilterPlanner(env, **BUDGET),
        "ParticleFilterPlanner, constant sigma 1 (the paper's)": ParticleFilterPlanner(env, anneal=1.0, **BUDGET),
        "MPPIPlanner, defaults (standardised, temperature 0.5)": MPPIPlanner(env, **BUDGET),
        "MPPIPlanner, raw returns, temperature 1 (TorchRL's)": MPPIPlanner(
            env, temperature=1.0, standardize=False, **BUDGET
        ),
    }
    costs = {}
    for name, planner in planners.items():
        runs = []
        for seed in range(args.seeds):
            torch.manual_seed(seed)
            runs.append(env.final_cost(planner, torch.zeros(2), mpc_steps=10))
        costs[name] = statistics.mean(runs)
    reference = costs["TorchRL CEMPlanner"]
    print(f"x <- x + a, reward -||x - target||^2, T=4 L=5 Q=100 M=10, 10 MPC steps, {args.seeds} seeds")
    print_table(
        ["planner", "mean final cost", "/ TorchRL CEM"],
        [[name, f"{cost:.4f}", f"{cost / reference:.2f}"] for name, cost in costs.items()],
    )


if __name__ == "__main__":
    main()
