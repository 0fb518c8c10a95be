"""One plan from a stored frame towards a later frame of the same held-out episode: what
``recipes/plan.py`` runs to look at a planner (its time, the cost it reaches, its subgoals as masks)."""

from __future__ import annotations

import time
from pathlib import Path

import torch
from omegaconf import DictConfig

from worlddp.data.dataset import PlayData
from worlddp.data.slots import open_slots
from worlddp.envs import get_task, keys
from worlddp.figures import plan_sheet
from worlddp.modules.oce import SLOTS
from worlddp.planning import (
    INIT_MEANS,
    PLAN,
    PLAN_COST,
    SUBGOALS,
    PlannerConfig,
    make_planner,
)
from worlddp.planning.cost import object_slot_cost, select_targets
from worlddp.planning.latent_env import planning_start
from worlddp.planning.prior import LatentPrior
from worlddp.runs.loaders import load_oce_run, load_world_model


def plan_latent_distance(plan: torch.Tensor, prior: LatentPrior) -> dict:
    """How far the plan's latent actions (..., T, A) lie from the latents of real play chunks: the median
    over its steps of the distance to the nearest real latent (per dimension in units of the real
    latents' spread), and that over the real latents' own median nearest-neighbour distance."""
    distance = float(prior.nearest_distance(plan).median())
    return {"plan_latent_distance": distance, "plan_latent_distance_ratio": distance / prior.typical_distance()}


def plan_between_frames(cfg: DictConfig, out_dir: Path) -> dict:
    """Plan from frame ``start`` of held-out episode ``episode`` to the frame ``offset`` steps later."""
    wm = load_world_model(cfg.dynamics_run, cfg.contact_run)
    if get_task(cfg.task).objects != get_task(wm.task).objects:
        raise ValueError(f"task={cfg.task} but the world model was trained on {wm.task} play data: pass task={wm.task}")
    planner_cfg = PlannerConfig.from_config(cfg.planner)
    env = wm.latent_env(planner_cfg)
    planner, seeds = make_planner(planner_cfg, env), wm.seeds(planner_cfg)
    oce_cfg, oce, _, _ = load_oce_run(wm.slot_card["source"]["run"])
    data = PlayData(wm.data, rendition=oce_cfg.rendition)
    data.join(open_slots(wm.data, wm.slots))
    split = data.held_out_split
    episodes = data.slots(split)
    if not 0 <= cfg.episode < len(episodes):
        raise ValueError(f"episode={cfg.episode}: the {split} split of {wm.data} has {len(episodes)} episodes")
    first = cfg.start - planner_cfg.history + 1
    if first < 0 or cfg.start + cfg.offset >= data.episode_len or cfg.offset < 1:
        raise ValueError(
            f"start={cfg.start}, offset={cfg.offset}, history={planner_cfg.history}: need history-1 <= start and "
            f"start + offset < {data.episode_len} (the episode length)"
        )
    base = int(episodes[cfg.episode]) * data.episode_len
    rows = data.gather(torch.arange(base + first, base + cfg.start + 1))
    goal_row = data.gather(torch.tensor([base + cfg.start + cfg.offset]))
    history, goal = rows[SLOTS][None], goal_row[SLOTS]  # (1, H, N, d), (1, N, d)
    mask, ref = select_targets(
        history[:, -1], goal, cfg.target if isinstance(cfg.target, (str, int)) else list(cfg.target)
    )
    start = planning_start(history, goal, mask, ref)
    torch.manual_seed(cfg.seed)
    began = time.perf_counter()
    if seeds is not None:
        start.set(INIT_MEANS, seeds(rows[keys.EE_POS][-1:], history[:, -1]))
    out = planner(start)
    seconds = time.perf_counter() - began
    metrics = {
        "task": wm.task,
        "planner": planner_cfg.name,
        "episode_slot": int(episodes[cfg.episode]),
        "start": cfg.start,
        "offset": cfg.offset,
        "planning_horizon": planner_cfg.planning_horizon,
        "num_candidates": planner_cfg.num_candidates,
        "optim_steps": planner_cfg.optim_steps,
        "top_k": planner_cfg.top_k,
        "plan_seconds": seconds,
        "threads": torch.get_num_threads(),
        "start_distance": object_slot_cost(history[:, -1], goal, mask).item(),
        "plan_distance": object_slot_cost(out[SUBGOALS][:, -1], goal, mask).item(),
        "plan_cost": out[PLAN_COST].item(),
    } | plan_latent_distance(out[PLAN], wm.latent_prior(planner_cfg.gap))
    labels = oce.entity_map(torch.cat([history[:, -1], out[SUBGOALS][0], goal]))  # (T + 2, g, g)
    captions = ["start", *[f"subgoal {t + 1}" for t in range(planner_cfg.planning_horizon)], "goal"]
    pixels = rows[keys.PIXELS][-1].numpy(), goal_row[keys.PIXELS][0].numpy()
    plan_sheet(*pixels, labels, captions, scale=max(1, 128 // pixels[0].shape[-1])).save(out_dir / "plan.png")
    return metrics
