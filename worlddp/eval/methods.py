"""The methods the harness evaluates, built from trained runs: ``dp`` (the diffusion policy alone,
towards the final goal image) and ``worlddp`` (planner subgoals tracked by the diffusion policy)."""

from __future__ import annotations

import torch
from omegaconf import DictConfig

from worlddp.data.play_suite import play_suite
from worlddp.envs import get_task
from worlddp.envs.suites import (
    DEFAULT_SUITE_SEED,
    EpisodeSuite,
    generate_suite,
    load_suite,
)
from worlddp.eval.harness import Method
from worlddp.planning import PlannerConfig, make_latent_env, make_planner, make_seeds
from worlddp.planning.models import load_world_model
from worlddp.policy import ChunkExecutor, TrainedPolicy, load_trained_policy
from worlddp.policy.hierarchical import (
    DEFAULT_STAGES,
    SUBGOAL,
    HierarchicalPolicy,
    SubgoalScheduler,
)
from worlddp.train.trainer import run_config


def _check_task(task: str, trained_on: str, what: str) -> None:
    if get_task(task).objects != get_task(trained_on).objects:
        raise ValueError(f"task={task} but the {what} was trained on {trained_on} play data: pass task={trained_on}")


def episode_suite(cfg: DictConfig, task: str) -> EpisodeSuite:
    """``suite``: ``test`` (the task's seeded 50-episode suite), ``play`` (a stored frame -> the frame
    ``play_offset`` steps later, in held-out episodes of the policy's play data) or a manifest path;
    its first ``episodes`` episodes."""
    if cfg.suite == "test":
        suite = generate_suite(task, cfg.episodes, seed=DEFAULT_SUITE_SEED)  # the first episodes of the seeded suite
    elif cfg.suite == "play":
        data = run_config(cfg.policy_run).data
        suite = play_suite(data, offset=cfg.play_offset, num_episodes=cfg.episodes, seed=cfg.seed)
    else:
        suite = load_suite(cfg.suite, task=task)
    return EpisodeSuite(task=suite.task, seed=suite.seed, episodes=suite.episodes[: cfg.episodes], source=suite.source)


def _decoder(trained: TrainedPolicy):
    """Slots (K, N, d) -> entity ids (K, g, g) through the OCE decoder."""
    decoder = trained.encoder.oce.decoder

    def decode(slots: torch.Tensor):
        with torch.no_grad():
            logits, _ = decoder(slots.reshape(-1, *slots.shape[-2:]))
        grid = int(logits.shape[-1] ** 0.5)
        return logits.argmax(1).reshape(-1, grid, grid).numpy().astype("uint8")

    return decode


def dp_method(cfg: DictConfig) -> Method:
    trained = load_trained_policy(cfg.policy_run)
    _check_task(cfg.task, trained.task, "policy")
    executor = ChunkExecutor(trained.policy, trained.encoder, replan_every=cfg.replan_every, inference_steps=cfg.inference_steps)
    info = {"policy_horizon": trained.policy.cfg.horizon, "inference_steps": cfg.inference_steps}
    return Method("dp", cfg.task, executor, executor.primer(), trained.image_size, trained.look, info=info)


def worlddp_method(cfg: DictConfig) -> Method:
    trained = load_trained_policy(cfg.policy_run)
    _check_task(cfg.task, trained.task, "policy")
    wm = load_world_model(cfg.dynamics_run, cfg.contact_run)
    _check_task(cfg.task, wm.task, "world model")
    if (wm.slot_card["num_slots"], wm.slot_card["slot_dim"]) != trained.encoder.slot_shape:
        raise ValueError(f"the world model's slots {wm.slot_card['num_slots']} x {wm.slot_card['slot_dim']} and the policy's encoder's {trained.encoder.slot_shape} differ: train both on one slot cache")
    planner_cfg = PlannerConfig.from_config(cfg.planner)
    env = make_latent_env(planner_cfg, wm.model.dynamics, len(get_task(cfg.task).objects), wm.contact_head, wm.contact_input)
    stages = list(cfg.stages) if cfg.stages is not None else DEFAULT_STAGES[cfg.task]
    steps = cfg.steps_per_subgoal or trained.policy.cfg.horizon
    scheduler = SubgoalScheduler(make_planner(planner_cfg, env), trained.encoder, stages, steps, make_seeds(planner_cfg, wm.model.encoder))
    executor = ChunkExecutor(trained.policy, trained.encoder, replan_every=cfg.replan_every, goal_key=SUBGOAL, inference_steps=cfg.inference_steps)
    policy = HierarchicalPolicy(scheduler, executor)
    info = {
        "planner": planner_cfg.name, "planning_horizon": planner_cfg.planning_horizon, "num_candidates": planner_cfg.num_candidates,
        "top_k": planner_cfg.top_k, "optim_steps": planner_cfg.optim_steps, "sigma": planner_cfg.sigma, "lambda_plan": planner_cfg.lambda_plan,
        "steps_per_subgoal": steps, "stages": stages, "policy_horizon": trained.policy.cfg.horizon,
    }
    return Method("worlddp", cfg.task, policy, policy.primer(), trained.image_size, trained.look, _decoder(trained), info)


METHODS = {"dp": dp_method, "worlddp": worlddp_method}
