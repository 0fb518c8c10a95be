"""Plan quality at equal budget on a trained world model, side by side: the particle filter and CEM, each
searching where the latents of real play chunks live (the latent prior: sigma in units of their spread,
candidates projected onto their box) and as before (unit sigma around zero, no bound).

    python benchmarks/plan_quality.py dynamics_run=RUN contact_run=RUN [pairs=12] [planner.optim_steps=10]

For ``pairs`` (frame, frame T x gap later) pairs of held-out play episodes it plans with each variant
from the same seed and prints the mean terminal cost, its ratio to CEM's with the prior, and how far the
plan's latents lie from real ones (median distance to the nearest real latent over the real latents'
own median nearest-neighbour distance: about 1 inside the data, much more off it).
"""

from __future__ import annotations

import statistics
import sys
from dataclasses import replace

import torch
from omegaconf import OmegaConf
from timing import print_table

import worlddp  # noqa: F401
from worlddp.data.dataset import PlayData
from worlddp.data.slots import open_slots
from worlddp.envs import keys
from worlddp.eval.planning import plan_latent_distance
from worlddp.modules.oce import SLOTS
from worlddp.pipeline.dry_run import composed
from worlddp.planning import (
    INIT_MEANS,
    PLAN,
    PLAN_COST,
    PlannerConfig,
    make_planner,
    planning_start,
    select_targets,
)
from worlddp.planning.cost import object_slot_cost
from worlddp.runs.loaders import load_world_model

VARIANTS = {  # name: (planner, search inside the latent prior)
    "PF, prior": ("pf", True),
    "PF, no prior (raw latent units, no box)": ("pf", False),
    "CEM, prior": ("cem", True),
    "CEM, TorchRL's (zero mean, unit std)": ("cem", False),
}


def main(argv: list[str]) -> None:
    cfg = composed("plan", [a for a in argv if not a.startswith("pairs=")])
    pairs = int(next((a.split("=", 1)[1] for a in argv if a.startswith("pairs=")), 12))
    torch.set_num_threads(cfg.threads)
    wm = load_world_model(cfg.dynamics_run, cfg.contact_run)
    base = PlannerConfig.from_config(OmegaConf.to_container(cfg.planner, resolve=True))
    span = base.planning_horizon * base.gap
    data = PlayData(wm.data)
    data.join(open_slots(wm.data, wm.slots))
    episodes = data.slots("val")
    generator = torch.Generator().manual_seed(0)
    starts = [
        (
            int(episodes[torch.randint(len(episodes), (1,), generator=generator)]),
            int(torch.randint(data.episode_len - span, (1,), generator=generator)),
        )
        for _ in range(pairs)
    ]
    prior = wm.latent_prior(base.gap)
    print(
        f"{wm.data}: {pairs} held-out pairs {span} steps apart, T={base.planning_horizon} Q={base.num_candidates} "
        f"M={base.top_k} "
        f"L={base.optim_steps} sigma={base.sigma}, {torch.get_num_threads()} thread(s)"
    )
    results, start_costs = {}, []
    for name, (planner_name, use_prior) in VARIANTS.items():
        planner_cfg = replace(base, name=planner_name, prior=use_prior)
        planner, seeds = make_planner(planner_cfg, wm.latent_env(planner_cfg)), wm.seeds(planner_cfg)
        costs, distances = [], []
        for k, (episode, step) in enumerate(starts):
            rows = data.gather(
                torch.tensor([episode * data.episode_len + step, episode * data.episode_len + step + span])
            )
            slots, goal = rows[SLOTS][:1, None], rows[SLOTS][1:]
            mask, reference = select_targets(slots[:, -1], goal, "all")
            start = planning_start(slots, goal, mask, reference)
            start_costs.append(object_slot_cost(slots[:, -1], goal, mask).item())
            torch.manual_seed(k)
            if seeds is not None:
                start.set(INIT_MEANS, seeds(rows[keys.EE_POS][:1], slots[:, -1]))
            out = planner(start)
            costs.append(out[PLAN_COST].item())
            distances.append(plan_latent_distance(out[PLAN], prior)["plan_latent_distance_ratio"])
        results[name] = (statistics.mean(costs), statistics.median(distances))
    reference = results["CEM, prior"][0]
    print(f"mean target-slot distance of the start frames to their goals: {statistics.mean(start_costs):.3e}")
    print_table(
        ["planner", "mean plan cost", "/ CEM with prior", "plan latents' distance to real ones (x typical)"],
        [
            [name, f"{cost:.3e}", f"{cost / reference:.2f}", f"{distance:.2f}"]
            for name, (cost, distance) in results.items()
        ],
    )


if __name__ == "__main__":
    main(sys.argv[1:])
