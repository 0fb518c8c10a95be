"""``dry_run=true``: compose every stage's config exactly as the pipeline would run it, build every model
at full size, print parameter counts and planned steps, and check that the settings agree (slots vs.
the task's entities, windows and chunks vs. the episode length, the planner's budget) without training."""

from __future__ import annotations

from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from worlddp.envs import get_task
from worlddp.envs.entities import ENTITY_WIDTH
from worlddp.modules.backbones import DinoV2, PixelPatches
from worlddp.pipeline.stages import (
    evaluate_overrides,
    override_value,
    plan_stages,
    rendition_of,
    stage_groups,
    states_of,
)
from worlddp.planning import PlannerConfig
from worlddp.planning.config import check_time_scale
from worlddp.runs.builders import (
    build_contact_head,
    build_oce,
    build_policy,
    build_world_model,
)

CONFIG_MODULE = "worlddp.conf"  # conf/ of the checkout, shipped in the package


def composed(config_name: str, overrides: list[str], resolve: bool = True) -> DictConfig:
    """A recipe's config for these overrides, composed by Hydra (inside a Hydra app, or not)."""
    from hydra import compose, initialize_config_module
    from hydra.core.global_hydra import GlobalHydra

    if GlobalHydra.instance().is_initialized():
        cfg = compose(config_name=config_name, overrides=overrides)
    else:
        with initialize_config_module(config_module=CONFIG_MODULE, version_base="1.3"):
            cfg = compose(config_name=config_name, overrides=overrides)
    if resolve:
        OmegaConf.resolve(cfg)
    return cfg


def _params(model) -> int:
    return sum(p.numel() for p in model.parameters())


def _perception(exp: DictConfig, train, spec) -> tuple[dict, list[dict], int | None, str]:
    """(the states' card, the perception models' rows, the contact head's reconstruction width, what the
    states are) of the pixel track's backbone and OCE, or of entity tokens (no models)."""
    if states_of(exp) == "entities":
        return {"num_slots": len(spec.entities), "slot_dim": ENTITY_WIDTH}, [], None, "entity tokens, nothing rendered"
    image_size = int(rendition_of(exp).split("px-")[0])
    oce_cfg = train("oce", [*exp.backbone, *exp.oce])
    backbone = DinoV2() if oce_cfg.backbone.name == "dinov2" else PixelPatches(oce_cfg.backbone.patch_size or 4)
    if image_size % backbone.patch_size:
        raise ValueError(
            f"render image_size={image_size} is not a multiple of the {oce_cfg.backbone.name} patch size "
            f"{backbone.patch_size}"
        )
    grid = image_size // backbone.patch_size
    oce = build_oce(oce_cfg, spec.entities, backbone.feature_dim, grid * grid)  # checks slots vs. entities
    slot_card = {"num_slots": oce_cfg.oce.num_slots, "slot_dim": oce_cfg.oce.slot_dim}
    rows = [
        {
            "stage": "oce",
            "model": f"backbone {oce_cfg.backbone.name} (frozen)",
            "params": _params(backbone),
            "steps": 0,
            "batch": 0,
        },
        {
            "stage": "oce",
            "model": f"OCE {slot_card['num_slots']} x {slot_card['slot_dim']}",
            "params": _params(oce),
            "steps": oce_cfg.train.steps,
            "batch": oce_cfg.batch_size,
        },
    ]
    return slot_card, rows, backbone.feature_dim, f"{image_size} px"


def dry_run(exp: DictConfig, log=print) -> list[dict]:
    if OmegaConf.is_missing(exp, "weights"):
        exp.weights = "NOT-NEEDED-FOR-A-DRY-RUN"
    spec = get_task(exp.task)
    episode_len = int(override_value(list(exp.collect), "episode_len", "200"))
    train = lambda stage, extra: composed("train", [f"stage={stage}", "data=DRY", "slots=DRY", *extra])  # noqa: E731
    slot_card, rows, reconstruction_dim, states = _perception(exp, train, spec)
    dyn_cfg = train("dynamics", list(exp.dynamics))
    world = build_world_model(dyn_cfg, slot_card)
    if dyn_cfg.dynamics.window > episode_len:
        raise ValueError(f"dynamics.window={dyn_cfg.dynamics.window} is longer than collect episode_len={episode_len}")
    if dyn_cfg.dynamics.window - 1 > world.encoder.cfg.max_len:
        raise ValueError(
            f"dynamics.window={dyn_cfg.dynamics.window} needs chunks of up to {dyn_cfg.dynamics.window - 1} actions, "
            f"the action encoder's max_len is {world.encoder.cfg.max_len}"
        )
    contact_cfg = train("contact", list(exp.contact))
    if contact_cfg.contact.input != "slots" and reconstruction_dim is None:
        raise ValueError("contact.input=reconstruction decodes OCE slots: entity states need contact.input=slots")
    in_dim = (
        slot_card["num_slots"] * slot_card["slot_dim"] if contact_cfg.contact.input == "slots" else reconstruction_dim
    )
    contact = build_contact_head(contact_cfg, in_dim, len(spec.objects))
    policy_cfg = train("policy", list(exp.policy))
    policy = build_policy(policy_cfg, slot_card)
    if policy.cfg.horizon >= episode_len:
        raise ValueError(f"policy.horizon={policy.cfg.horizon} must be shorter than collect episode_len={episode_len}")
    rows += [
        {
            "stage": "dynamics",
            "model": f"action encoder + CDiT depth {dyn_cfg.dynamics.depth}",
            "params": _params(world),
            "steps": dyn_cfg.train.steps,
            "batch": dyn_cfg.batch_size,
        },
        {
            "stage": "contact",
            "model": "contact head",
            "params": _params(contact),
            "steps": contact_cfg.train.steps,
            "batch": contact_cfg.batch_size,
        },
        {
            "stage": "policy",
            "model": f"DP{policy.cfg.horizon} depth {policy.cfg.depth}",
            "params": _params(policy.net),
            "steps": policy_cfg.train.steps,
            "batch": policy_cfg.batch_size,
        },
    ]
    for task in [exp.task, *exp.also_evaluate]:
        if get_task(task).objects != spec.objects:
            raise ValueError(
                f"also_evaluate task {task} has other objects than {exp.task}, whose models the pipeline trains"
            )
        for name in exp.planners:
            planner = PlannerConfig.from_config(
                composed(
                    "evaluate", [f"task={task}", f"planner={name}", "policy_run=DRY", *evaluate_overrides(exp, task)]
                ).planner
            )
            check_time_scale(
                planner,
                min(dyn_cfg.dynamics.window, episode_len),
                dyn_cfg.dynamics.n_frames,
                dyn_cfg.dynamics.stride,
                where=f"experiment.dynamics ({exp.name})",
            )
            rows.append(
                {
                    "stage": f"eval {task}",
                    "model": f"planner {name}: T={planner.planning_horizon} Q={planner.num_candidates} "
                    f"M={planner.top_k} L={planner.optim_steps} sigma={planner.sigma} lambda={planner.lambda_plan}",
                    "params": 0,
                    "steps": 0,
                    "batch": 0,
                }
            )
    stage_groups(exp, plan_stages(exp, Path("DRY")))  # refuses an experiment.concurrent that may not run at once
    for row in exp.get("ablations") or []:  # composing the row's evaluation refuses a row conf/row/ lacks
        composed("evaluate", [f"task={exp.task}", f"row={row}", "runs=DRY", *evaluate_overrides(exp, exp.task)])
    log(
        f"experiment {exp.name}: task {exp.task}, {states}, episodes of {episode_len} steps — every model built, "
        "settings agree"
    )
    log("| stage | model | parameters | steps | batch |")
    log("|---|---|---|---|---|")
    for r in rows:
        log(f"| {r['stage']} | {r['model']} | {r['params'] / 1e6:.2f} M | {r['steps'] or '–'} | {r['batch'] or '–'} |")
    return rows
