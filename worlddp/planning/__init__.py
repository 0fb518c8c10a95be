"""Planning in the latent space of the world model: the latent env, the object-centric cost, the
particle filter (and CEM / MPPI) as ``MPCPlannerBase`` subclasses, and keypoint seeds."""

from worlddp.planning.config import (
    PLANNERS,
    PlannerConfig,
    make_latent_env,
    make_planner,
    make_seeds,
)
from worlddp.planning.cost import ObjectCentricCost, select_targets
from worlddp.planning.latent_env import LatentEnv, planning_start
from worlddp.planning.planners import (
    INIT_MEANS,
    PARTICLES,
    PLAN,
    PLAN_COST,
    SUBGOALS,
    CEMPlanner,
    MPPIPlanner,
    ParticleFilterPlanner,
    SamplingPlanner,
)
from worlddp.planning.seeds import KeypointSeeds

__all__ = [
    "PLANNERS",
    "PlannerConfig",
    "make_latent_env",
    "make_planner",
    "make_seeds",
    "ObjectCentricCost",
    "select_targets",
    "LatentEnv",
    "planning_start",
    "INIT_MEANS",
    "PARTICLES",
    "PLAN",
    "PLAN_COST",
    "SUBGOALS",
    "CEMPlanner",
    "MPPIPlanner",
    "ParticleFilterPlanner",
    "SamplingPlanner",
    "KeypointSeeds",
]
