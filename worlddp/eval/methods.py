"""The methods the harness evaluates, built from trained runs and the ``method`` config group:

* ``worlddp``: planner subgoals tracked by the diffusion policy (``method.target=image``: the cost over
  every slot, the image-embedding-cost ablation; patch-state runs: WorldDP "w/o OCE").
* ``dp``: the diffusion policy alone, towards the final goal image (DP40 / DP100).
* ``hecrl``: HECRL*, subgoals from a diffusion model over slots, tracked by the diffusion policy.
* ``mpc``: WorldDP "w/o DP", the planner optimising raw action chunks, played open loop.
* ``dinowm`` / ``lewm``: flat CEM over raw action chunks on a patch-state / LeWM world model.

``build_method`` builds one and puts the wrist-camera grasp correction between its policy and the env
(``grasp_correction``: on for WorldDP's rows by default, as in the paper; false gives the "w/o GC" row).
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace

from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDictBase
from torchrl.envs import Compose

from worlddp.data.entity_states import task_layout
from worlddp.data.play_suite import play_suite
from worlddp.data.slots import run_slot_card
from worlddp.data.storage import load_card
from worlddp.data.trajectory_suite import check_held_out, trajectory_suite
from worlddp.envs import get_task
from worlddp.envs.entities import slide_objects
from worlddp.envs.suites import (
    DEFAULT_SUITE_SEED,
    EpisodeSuite,
    generate_suite,
    load_suite,
)
from worlddp.eval.harness import Method, rerun_episode
from worlddp.modules.state_encoders import EntityStateEncoder
from worlddp.planning import PlannerConfig, make_planner
from worlddp.planning.grasp_goal import GraspGoal
from worlddp.planning.models import TrainedWorldModel
from worlddp.planning.slide_coupling import SlideCoupling
from worlddp.policy import ChunkExecutor, TrainedPolicy
from worlddp.policy.grasp import GraspCorrected, GraspCorrection, GraspCorrectionConfig, graspable_entities
from worlddp.policy.hierarchical import (
    DEFAULT_STAGES,
    GeneratedSubgoals,
    HierarchicalPolicy,
    PlannedSubgoals,
    SubgoalScheduler,
    scored_objects,
)
from worlddp.policy.hold import GoalHold
from worlddp.policy.keys import SUBGOAL
from worlddp.policy.mpc import RecedingChunkMPC
from worlddp.policy.time_scales import TimeScaledSubgoals
from worlddp.runs.builders import build_subgoal_model
from worlddp.runs.loaders import load_pixel_decoder, load_trained_policy, load_world_model
from worlddp.runs.reading import load_run, run_config


def _check_task(task: str, trained_on: str, what: str) -> None:
    if get_task(task).objects != get_task(trained_on).objects:
        raise ValueError(f"task={task} but the {what} was trained on {trained_on} play data: pass task={trained_on}")


def episode_suite(cfg: DictConfig, task: str) -> EpisodeSuite:
    """``suite``: ``trajectory`` (the paper's protocol: frame -> the state ``trajectory_offset`` steps later
    in held-out oracle play episodes), ``layout`` (the task's seeded random layouts), ``play`` (a stored
    frame -> the frame ``play_offset`` steps later, in held-out episodes of the policy's play data) or a
    manifest path; its first ``episodes`` episodes. A trajectory suite is refused when a training dataset
    of the method shares its play seed."""
    if cfg.suite == "trajectory":
        suite = trajectory_suite(task, cfg.episodes, offset=cfg.trajectory_offset)
    elif cfg.suite == "layout":
        suite = generate_suite(task, cfg.episodes, seed=DEFAULT_SUITE_SEED)  # the first episodes of the seeded suite
    elif cfg.suite == "play":
        data = run_config(cfg.policy_run or cfg.dynamics_run).data
        suite = play_suite(data, offset=cfg.play_offset, num_episodes=cfg.episodes, seed=cfg.seed)
    else:
        suite = load_suite(cfg.suite, task=task)
    for run in (cfg.policy_run, cfg.dynamics_run):
        if run is not None and suite.kind == "trajectory":
            data = run_config(run).get("data")
            if data is not None:
                check_held_out(suite, load_card(data)["collection"], data)
    return suite.head(cfg.episodes)


def episode_budget(cfg: DictConfig, suite: EpisodeSuite) -> int:
    """``budget``, else the trajectory suites' own (twice their offset), else the task's."""
    if cfg.budget:
        return int(cfg.budget)
    if suite.kind == "trajectory":
        return 2 * int(suite.provenance["offset"])
    return get_task(suite.task).budget


@dataclass
class EpisodeRerun:
    """The method and suite an evaluate config builds, to re-run its episodes one at a time in this process
    as the evaluation ran them (the diagnostics under ``benchmarks/``): ``rerun(index, steps=None)``."""

    method: Method
    suite: EpisodeSuite
    budget: int
    seed: int

    @classmethod
    def from_config(cls, cfg: DictConfig) -> EpisodeRerun:
        suite = episode_suite(cfg, cfg.task)
        return cls(build_method(cfg), suite, episode_budget(cfg, suite), int(cfg.seed))

    def __call__(self, index: int, steps: int | None = None) -> TensorDictBase:
        return rerun_episode(self.method, self.suite, self.budget, index, self.seed, steps)


def _subgoal_images(cfg: DictConfig):
    """A pixel decoder run's images of subgoal slots, for the GIFs (``decoder_run``; None without one)."""
    return None if cfg.get("decoder_run") is None else load_pixel_decoder(cfg.decoder_run).images


def _decoder(encoder):
    """Slots (K, N, d) -> entity ids (K, g, g) through the OCE decoder (None for other states)."""
    return encoder.oce.entity_map if hasattr(encoder, "oce") else None


def _policy(cfg: DictConfig) -> TrainedPolicy:
    if cfg.policy_run is None:
        raise ValueError(f"method={cfg.method.name} needs policy_run=RUN (a recipes/train.py stage=policy run)")
    trained = load_trained_policy(cfg.policy_run)
    _check_task(cfg.task, trained.task, "policy")
    return trained


DEFAULT_REPLAN_EVERY = 10  # worlddp: DP actions played before a new chunk towards the same subgoal (closed loop)


def _world_model(cfg: DictConfig, contact: bool = True) -> TrainedWorldModel:
    if cfg.dynamics_run is None:
        raise ValueError(f"method={cfg.method.name} needs dynamics_run=RUN (a stage=dynamics or stage=lewm run)")
    wm = load_world_model(cfg.dynamics_run, cfg.contact_run if contact else None, cfg.ensemble_runs)
    _check_task(cfg.task, wm.task, "world model")
    return wm


def _same_states(wm: TrainedWorldModel, trained: TrainedPolicy) -> None:
    if (wm.slot_card["num_slots"], wm.slot_card["slot_dim"]) != trained.encoder.slot_shape:
        raise ValueError(
            f"the world model's states {wm.slot_card['num_slots']} x {wm.slot_card['slot_dim']} and the policy's "
            "encoder's "
            f"{trained.encoder.slot_shape} differ: train both on one state cache"
        )


def _stages(cfg: DictConfig, wm: TrainedWorldModel) -> list:
    if cfg.method.get("target") is not None:
        return [cfg.method.target]
    if not wm.object_tokens:
        return ["image"]  # patch states have no object slots to single out
    return list(cfg.stages) if cfg.stages is not None else DEFAULT_STAGES[cfg.task]


def _skip_placed(cfg: DictConfig) -> bool:
    """Whether the stages whose objects are all placed are skipped: the config's, else only cube-triple's."""
    return cfg.skip_placed if cfg.skip_placed is not None else cfg.task == "cube-triple"


def _grasp_goal(cfg: DictConfig, trained: TrainedPolicy) -> GraspGoal | None:
    """``grasp_first``'s grasp (cubes) and reach (buttons, handles) states, on the entity-state track only
    (they read object positions from entity tokens): of every object (true) or of the named ones."""
    if not cfg.grasp_first:
        return None
    if not isinstance(trained.encoder, EntityStateEncoder):
        raise ValueError(
            "grasp_first=true reads object positions from entity tokens: use an entity-state run (states=entities)"
        )
    return GraspGoal(trained.encoder, task_layout(cfg.task), grasped_first(cfg.task, cfg.grasp_first))


def grasped_first(task: str, grasp_first) -> list[int] | None:
    """The indices of the objects ``grasp_first`` (true, a name or a list of names) names; None for true:
    every object."""
    if grasp_first is True:
        return None
    names = [grasp_first] if isinstance(grasp_first, str) else list(grasp_first)
    return get_task(task).object_indices(names, "grasp_first")


def _label(cfg: DictConfig) -> dict:
    """The row's name in tables, when the config gives one (else ``report.method_label`` derives it)."""
    return {"label": cfg.label} if cfg.label else {}


def dp_method(cfg: DictConfig) -> Method:
    trained = _policy(cfg)
    executor = ChunkExecutor(
        trained.policy,
        trained.encoder,
        replan_every=cfg.replan_every,
        inference_steps=cfg.inference_steps,
        compile=cfg.compile,
    )
    horizon = trained.policy.cfg.horizon
    info = _label(cfg) | {"policy_horizon": horizon, "inference_steps": cfg.inference_steps}
    return Method("dp", cfg.task, executor, executor.primer(), trained.image_size, trained.look, info=info)


def _planner_info(planner_cfg: PlannerConfig) -> dict:
    return {
        "planner": planner_cfg.name,
        "planning_horizon": planner_cfg.planning_horizon,
        "num_candidates": planner_cfg.num_candidates,
        "top_k": planner_cfg.top_k,
        "optim_steps": planner_cfg.optim_steps,
        "sigma": planner_cfg.sigma,
        "lambda_plan": planner_cfg.lambda_plan,
        "lambda_motion": planner_cfg.lambda_motion,
        "running_cost": planner_cfg.running_cost,
    }


def _slide_planner(cfg: DictConfig, planner_cfg: PlannerConfig, trained: TrainedPolicy) -> PlannerConfig | None:
    """``slide_gap``'s planner: the configured one with that gap and ``slide_horizon`` moves (None: off)."""
    if cfg.slide_gap is None:
        if cfg.slide_coupling is not None:
            raise ValueError("slide_coupling charges the moves of slide_gap's planner: set slide_gap too (e.g. 16)")
        return None
    if not isinstance(trained.encoder, EntityStateEncoder):
        raise ValueError(
            "slide_gap sees a handle touched through entity tokens: use an entity-state run (states=entities), "
            "or set slide_gap=null"
        )
    if cfg.steps_per_subgoal is not None:
        raise ValueError("slide_gap tracks each subgoal for its planner's gap: leave steps_per_subgoal=null")
    return replace(planner_cfg, gap=int(cfg.slide_gap), planning_horizon=int(cfg.slide_horizon))


def worlddp_method(cfg: DictConfig) -> Method:
    trained, wm = _policy(cfg), _world_model(cfg)
    _same_states(wm, trained)
    planner_cfg = PlannerConfig.from_config(cfg.planner)
    stages = _stages(cfg, wm)
    steps = cfg.steps_per_subgoal or planner_cfg.gap
    skip_placed = _skip_placed(cfg)
    grasp_goal = _grasp_goal(cfg, trained)
    slide_cfg = _slide_planner(cfg, planner_cfg, trained)

    def planned(config: PlannerConfig, move_penalty: SlideCoupling | None = None) -> PlannedSubgoals:
        return PlannedSubgoals(
            make_planner(config, wm.latent_env(config, move_penalty=move_penalty)),
            stages,
            wm.seeds(config),
            len(get_task(cfg.task).objects),
            skip_placed=skip_placed,
            leave_placed=cfg.leave_placed,
            grasp_goal=grasp_goal,
        )

    source = planned(planner_cfg)
    if slide_cfg is not None:
        reach = grasp_goal or GraspGoal(trained.encoder, task_layout(cfg.task))
        slides = slide_objects(get_task(cfg.task).objects)
        coupling = None if cfg.slide_coupling is None else SlideCoupling(reach, slides, cfg.slide_coupling)
        source = TimeScaledSubgoals(source, planned(slide_cfg, coupling), steps, slide_cfg.gap, slides, reach)
    replan_every = cfg.replan_every or min(DEFAULT_REPLAN_EVERY, trained.policy.cfg.horizon)
    executor = ChunkExecutor(
        trained.policy,
        trained.encoder,
        replan_every=replan_every,
        goal_key=SUBGOAL,
        inference_steps=cfg.inference_steps,
        compile=cfg.compile,
    )
    scheduler = SubgoalScheduler(
        source, trained.encoder, steps, behind_ratio=cfg.behind_ratio, scored=scored_objects(cfg.task)
    )
    hold = GoalHold(scored_objects(cfg.task)) if cfg.hold_at_goal else None
    policy = HierarchicalPolicy(scheduler, executor, hold)
    info = (
        _label(cfg)
        | _planner_info(planner_cfg)
        | {
            "gap": planner_cfg.gap,
            "steps_per_subgoal": steps,
            "slide_gap": cfg.slide_gap,
            "slide_horizon": cfg.slide_horizon if cfg.slide_gap is not None else None,
            "slide_coupling": cfg.slide_coupling,
            "replan_every": replan_every,
            "behind_ratio": cfg.behind_ratio,
            "skip_placed": skip_placed,
            "leave_placed": cfg.leave_placed,
            "grasp_first": list(cfg.grasp_first) if OmegaConf.is_list(cfg.grasp_first) else cfg.grasp_first,
            "hold_at_goal": cfg.hold_at_goal,
            "stages": stages,
            "policy_horizon": trained.policy.cfg.horizon,
            "contact": wm.contact_head is not None,
            "object_states": wm.object_tokens,
            "latent_prior": planner_cfg.prior,
            "ensemble_members": len(wm.members),
        }
    )
    return Method(
        "worlddp",
        cfg.task,
        policy,
        policy.primer(),
        trained.image_size,
        trained.look,
        _decoder(trained.encoder),
        info,
        subgoal_images=_subgoal_images(cfg),
    )


def hecrl_method(cfg: DictConfig) -> Method:
    trained = _policy(cfg)
    if cfg.subgoal_run is None:
        raise ValueError(
            "method=hecrl needs subgoal_run=RUN (a recipes/train.py stage=subgoals run on the policy's slot cache)"
        )
    run_cfg = run_config(cfg.subgoal_run)
    slot_card = run_slot_card(run_cfg)
    if (slot_card["num_slots"], slot_card["slot_dim"]) != trained.encoder.slot_shape:
        raise ValueError(
            f"the subgoal generator's slots {slot_card['num_slots']} x {slot_card['slot_dim']} and the policy's "
            f"{trained.encoder.slot_shape} differ"
        )
    _, generator = load_run(cfg.subgoal_run, lambda c: build_subgoal_model(c, slot_card), "subgoals")
    steps = cfg.steps_per_subgoal or trained.policy.cfg.horizon
    scheduler = SubgoalScheduler(
        GeneratedSubgoals(generator.requires_grad_(False), cfg.inference_steps), trained.encoder, steps
    )
    executor = ChunkExecutor(
        trained.policy,
        trained.encoder,
        replan_every=cfg.replan_every,
        goal_key=SUBGOAL,
        inference_steps=cfg.inference_steps,
        compile=cfg.compile,
    )
    policy = HierarchicalPolicy(scheduler, executor)
    info = _label(cfg) | {
        "steps_per_subgoal": steps,
        "policy_horizon": trained.policy.cfg.horizon,
        "subgoal_spacing": run_cfg.subgoals.spacing,
    }
    return Method(
        "hecrl",
        cfg.task,
        policy,
        policy.primer(),
        trained.image_size,
        trained.look,
        _decoder(trained.encoder),
        info,
        subgoal_images=_subgoal_images(cfg),
    )


def _mpc_planner_config(cfg: DictConfig) -> PlannerConfig:
    """``method=mpc``: the ``planner`` group with the method's chunk as its gap; the baselines: their own
    CEM (``method.planner``) over ``method.horizon`` chunks of ``method.chunk`` steps, no contact term."""
    m = cfg.method
    if m.get("planner") is None:
        base = OmegaConf.to_container(cfg.planner, resolve=True)
        return PlannerConfig.from_config(base | ({"gap": m.chunk} if m.chunk else {}))
    accelerator = {"compile": cfg.planner.compile, "bf16": cfg.planner.bf16}  # the planner group's flags
    return PlannerConfig.from_config(
        OmegaConf.to_container(m.planner, resolve=True)
        | {"planning_horizon": m.horizon, "gap": m.chunk, "seeds": "none"}
        | accelerator
    )


def mpc_method(cfg: DictConfig) -> Method:
    m = cfg.method
    baseline = m.get("planner") is not None
    wm = _world_model(cfg, contact=not baseline)
    planner_cfg = _mpc_planner_config(cfg)
    env = wm.latent_env(planner_cfg, raw_actions=True)
    budget = m.budget[cfg.task] if baseline else m.budget
    target = _stages(cfg, wm)[0]
    seeds = wm.seeds(planner_cfg)
    policy = RecedingChunkMPC(
        make_planner(planner_cfg, env),
        wm.state_encoder,
        target,
        m.execute,
        budget,
        seeds,
        len(get_task(cfg.task).objects),
    )
    info = (
        _label(cfg)
        | _planner_info(planner_cfg)
        | {
            "chunk": planner_cfg.gap,
            "execute": m.execute,
            "budget_chunks": budget,
            "target": target,
        }
    )
    return Method(m.name, cfg.task, policy, policy.primer(), wm.image_size, wm.look, info=info)


METHODS = {
    "worlddp": worlddp_method,
    "dp": dp_method,
    "hecrl": hecrl_method,
    "mpc": mpc_method,
    "dinowm": mpc_method,
    "lewm": mpc_method,
}


GRASP_CORRECTED_BY_DEFAULT = ("worlddp",)  # the paper corrects WorldDP's grasps; the baselines run as published


def grasp_correction_on(cfg: DictConfig) -> bool:
    """``grasp_correction`` true / false, or null: on for the methods of ``GRASP_CORRECTED_BY_DEFAULT``."""
    chosen = cfg.get("grasp_correction")
    return cfg.method.name in GRASP_CORRECTED_BY_DEFAULT if chosen is None else bool(chosen)


def with_grasp_correction(method: Method, correction: GraspCorrection) -> Method:
    """The method with ``correction`` between its policy and the env (and the wrist camera on its env)."""
    return replace(
        method,
        policy=GraspCorrected(method.policy, correction),
        env_transform=Compose(method.env_transform.clone(), correction.env_transform()),
        info=method.info | {"grasp_correction": True, "grasp": vars(correction.cfg)},
    )


def build_method(cfg: DictConfig) -> Method:
    """The method ``cfg.method.name`` from its trained runs, grasp-corrected where ``grasp_correction_on``."""
    if cfg.method.name not in METHODS:
        raise ValueError(f"method={cfg.method.name!r} is not one of {', '.join(METHODS)}")
    method = METHODS[cfg.method.name](cfg)
    if not grasp_correction_on(cfg):
        return replace(method, info=method.info | {"grasp_correction": False})
    return with_grasp_correction(method, GraspCorrection(graspable_entities(cfg.task), grasp_config(cfg)))


def grasp_config(cfg: DictConfig) -> GraspCorrectionConfig:
    """``grasp: {...}`` as a ``GraspCorrectionConfig``; a key it does not have is refused by name."""
    given = {} if cfg.get("grasp") is None else OmegaConf.to_container(cfg.grasp, resolve=True)
    unknown = sorted(set(given) - {f.name for f in fields(GraspCorrectionConfig)})
    if unknown:
        known = ", ".join(f.name for f in fields(GraspCorrectionConfig))
        raise ValueError(f"grasp: unknown key(s) {unknown}; the grasp correction's parameters are {known}")
    return GraspCorrectionConfig(**given)
