"""Planner time at equal budget, side by side: our batched particle filter, TorchRL's ``CEMPlanner`` and
the paper's per-particle loop (Algorithm 1 as written), on one world model (paper-size CDiT, random
weights: the time does not depend on them) with the contact term in the cost.

    python benchmarks/planning.py [--task cube-single] [--optim-steps 3] [--threads 1] [--full] [--compile]
                                  [--bf16] [--device cuda]

Prints seconds per plan (median of ``repeats``; the loop runs once) and the ratios PF / CEM and
loop / PF. ``--full`` also times one plan of the PF at the paper's settings for cube-single and
cube-triple (T=3, Q=600, M=10, L=20 and L=10). ``--compile`` also times the PF with the CDiT step
under ``torch.compile`` (``planner.compile=true``), its first (compiling) call apart; ``--bf16`` the
PF with the CDiT step under bfloat16 autocast (``planner.bf16=true``). ``--device`` runs it all there.
"""

from __future__ import annotations

import argparse

import torch
from timing import device_label, median_seconds
from torchrl.modules import CEMPlanner as TorchRLCEM

from worlddp.envs import get_task
from worlddp.modules.dynamics import CDiT, CDiTConfig, ContactHead, ContactHeadConfig
from worlddp.planning import (
    ObjectCentricCost,
    ParticleFilterPlanner,
    planning_start,
    select_targets,
)
from worlddp.planning.latent_env import LatentEnv

SLOTS = {"cube-single": (3, 64), "cube-triple": (5, 128)}
PAPER = {
    "cube-single": dict(sigma=1.0, optim_steps=20, lambda_plan=0.1),
    "cube-triple": dict(sigma=0.5, optim_steps=10, lambda_plan=0.05),
}
GAP = 30.0


def world(
    task: str, lambda_plan: float, device: str, compile: bool = False, bf16: bool = False
) -> tuple[LatentEnv, CDiT, ObjectCentricCost]:
    torch.manual_seed(0)
    n, d = SLOTS[task]
    objects = len(get_task(task).objects)
    dynamics = CDiT(CDiTConfig(num_slots=n, slot_dim=d)).eval().to(device)
    head = ContactHead(ContactHeadConfig(num_objects=objects), in_dim=n * d).to(device)
    cost = ObjectCentricCost(head, lambda s: s.flatten(-2), lambda_plan)
    return LatentEnv(dynamics, objects, cost, gap=GAP, compile=compile, bf16=bf16), dynamics, cost


def start_of(task: str, device: str):
    n, d = SLOTS[task]
    slots, goal = torch.randn(1, 1, n, d, device=device), torch.randn(1, n, d, device=device)
    return planning_start(slots, goal, *select_targets(slots[:, -1], goal, "all"))


def per_particle_loop(
    dynamics: CDiT, cost: ObjectCentricCost, start, horizon: int, candidates: int, top_k: int, steps: int, sigma: float
):
    """Algorithm 1 of the paper: each particle rolled out and scored on its own."""
    history, goal = start["slot_history"], start["goal_slots"]
    mask, ref = start["target_mask"], start["contact_ref"]
    device = history.device
    means = torch.zeros(1, horizon, dynamics.cfg.latent_dim, device=device)
    gaps = torch.full((1, horizon), GAP, device=device)
    for _ in range(steps):
        noise = torch.randn(candidates, horizon, dynamics.cfg.latent_dim, device=device)
        particles = means[torch.arange(candidates, device=device) % len(means)] + sigma * noise
        costs = []
        for particle in particles:
            states = dynamics.rollout(history, particle[None], gaps)  # (1, T, N, d)
            contact = cost.contact_probs(states).amax(1)  # (1, O): the trajectory's contact
            costs.append(cost(states[:, -1], contact, goal, mask, ref).item())
        means = particles[torch.tensor(costs).topk(top_k, largest=False).indices]
    return means[0]


def pf_variant(task: str, device: str, start, budget: dict, repeats: int, **flags) -> tuple[float, float]:
    """(first call s, median s per plan after it) of the PF on a latent env built with ``flags``
    (``compile`` / ``bf16``); the first call warms up, or compiles."""
    env, _, _ = world(task, PAPER[task]["lambda_plan"], device, **flags)
    planner = ParticleFilterPlanner(env, sigma=PAPER[task]["sigma"], **budget)
    with torch.inference_mode():
        first = median_seconds(lambda: planner(start.clone()), 1)
        return first, median_seconds(lambda: planner(start.clone()), repeats)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="cube-single", choices=sorted(SLOTS))
    parser.add_argument("--horizon", type=int, default=3)
    parser.add_argument("--candidates", type=int, default=600)
    parser.add_argument("--top-k", type=int, default=10)
    parser.add_argument("--optim-steps", type=int, default=3)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--full", action="store_true", help="also time full plans at the paper's settings")
    parser.add_argument("--compile", action="store_true", help="also time the PF with torch.compile of the CDiT step")
    parser.add_argument(
        "--bf16", action="store_true", help="also time the PF with the CDiT step under bfloat16 autocast"
    )
    parser.add_argument("--device", default="cpu", help="cpu or cuda")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    budget = dict(
        planning_horizon=args.horizon, optim_steps=args.optim_steps, num_candidates=args.candidates, top_k=args.top_k
    )
    device = args.device
    env, dynamics, cost = world(args.task, PAPER[args.task]["lambda_plan"], device)
    start = start_of(args.task, device)
    pf = ParticleFilterPlanner(env, sigma=PAPER[args.task]["sigma"], **budget)
    cem = TorchRLCEM(env, **budget)
    with torch.inference_mode():
        pf(start.clone())  # warm-up
        times = {
            "pf": median_seconds(lambda: pf(start.clone()), args.repeats),
            "torchrl_cem": median_seconds(lambda: cem(start.clone()), args.repeats),
            "per_particle_loop": median_seconds(
                lambda: per_particle_loop(
                    dynamics, cost, start, args.horizon, args.candidates, args.top_k, args.optim_steps, pf.sigma
                ),
                1,
            ),
        }
    rollouts = args.candidates * args.optim_steps
    where = device_label(device, args.threads)
    print(
        f"{args.task}: T={args.horizon}, Q={args.candidates}, M={args.top_k}, L={args.optim_steps} ({rollouts} "
        f"rollouts), {where}"
    )
    print("| planner | s per plan |")
    print("|---|---|")
    for name, value in times.items():
        print(f"| {name} | {value:.2f} |")
    print(
        f"pf / torchrl_cem: {times['pf'] / times['torchrl_cem']:.2f}x   per_particle_loop / pf: "
        f"{times['per_particle_loop'] / times['pf']:.1f}x"
    )
    if args.bf16:
        _, seconds = pf_variant(args.task, device, start, budget, args.repeats, bf16=True)
        print(f"| pf, bf16 CDiT step | {seconds:.2f} |")
        print(f"pf bf16 / pf float32: {seconds / times['pf']:.2f}x")
    if args.compile:
        first, seconds = pf_variant(args.task, device, start, budget, args.repeats, compile=True)
        print(f"| pf, compiled CDiT step | {seconds:.2f} | (first call, compiling: {first:.1f} s)")
        print(f"pf compiled / pf eager: {seconds / times['pf']:.2f}x")
    if args.full:
        print("full plans at the paper's settings (T=3, Q=600, M=10):")
        for task, paper in PAPER.items():
            env, _, _ = world(task, paper["lambda_plan"], device)
            planner = ParticleFilterPlanner(env, 3, paper["optim_steps"], 600, 10, sigma=paper["sigma"])
            start = start_of(task, device)
            with torch.inference_mode():
                print(
                    f"| {task} | L={paper['optim_steps']} | {median_seconds(lambda: planner(start.clone()), 1):.1f} s |"
                )


if __name__ == "__main__":
    main()
