"""The planners on any TorchRL model env: TorchRL's own mock model env and a quadratic one, beside
``torchrl.modules.CEMPlanner``: actions in spec, batches () and (4,), determinism under a seed, and on
the quadratic problem a final cost near CEM's (the figures: benchmarks/planners_quadratic.py)."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule, TensorDictSequential
from torchrl.modules import CEMPlanner as TorchRLCEM
from torchrl.testing.mocking_classes import DummyModelBasedEnvBase

from worlddp.planning import (
    PLAN,
    PLAN_COST,
    SUBGOALS,
    CEMPlanner,
    MPPIPlanner,
    ParticleFilterPlanner,
    PlannerConfig,
)
from worlddp.planning.toy import QuadraticModelEnv

BUDGET = dict(planning_horizon=4, optim_steps=5, num_candidates=100, top_k=10)
PLANNERS = {
    "pf": lambda env: ParticleFilterPlanner(env, sigma=PlannerConfig.sigma, anneal=PlannerConfig.anneal, **BUDGET),
    "cem": lambda env: CEMPlanner(env, **BUDGET),
    "mppi": lambda env: MPPIPlanner(env, **BUDGET),
    "torchrl-cem": lambda env: TorchRLCEM(env, **BUDGET),
}


class _Concat(torch.nn.Module):
    def __init__(self):
        super().__init__()
        self.linear = torch.nn.Linear(5, 4)

    def forward(self, observation, action):
        return self.linear(torch.cat([observation, action], -1))


def mock_env() -> DummyModelBasedEnvBase:
    """TorchRL's mock model env with the world model of its docstring example."""
    torch.manual_seed(0)
    model = TensorDictSequential(
        TensorDictModule(_Concat(), in_keys=["hidden_observation", "action"], out_keys=["hidden_observation"]),
        TensorDictModule(torch.nn.Linear(4, 1), in_keys=["hidden_observation"], out_keys=["reward"]),
    )
    return DummyModelBasedEnvBase(model)


def _start(env, batch: tuple[int, ...]) -> TensorDict:
    key = "hidden_observation" if isinstance(env, DummyModelBasedEnvBase) else "x"
    return TensorDict({key: torch.randn(*batch, env.observation_spec[key].shape[-1])}, batch_size=batch)


@pytest.mark.parametrize("name", list(PLANNERS))
@pytest.mark.parametrize(
    "make_env", [mock_env, lambda: QuadraticModelEnv(torch.tensor([3.0, -2.0]))], ids=["torchrl-mock", "quadratic"]
)
@pytest.mark.parametrize("batch", [(), (4,)], ids=["batch()", "batch(4)"])
def test_every_planner_plans_on_any_model_env(name, make_env, batch):
    env = make_env()
    if name == "torchrl-cem" and batch:
        pytest.skip("torchrl's CEMPlanner plans one start at a time")
    planner = PLANNERS[name](env)
    start = _start(env, batch)
    torch.manual_seed(1)
    first = planner(start.clone())
    torch.manual_seed(1)
    again = planner(start.clone())
    action = first["action"]
    assert action.shape == (*batch, *env.action_spec.shape) and env.action_spec.is_in(action)
    assert torch.isfinite(action).all() and torch.equal(action, again["action"]), "deterministic under a seed"
    if name != "torchrl-cem":
        assert first[PLAN].shape == (*batch, BUDGET["planning_horizon"], *env.action_spec.shape)
        assert SUBGOALS not in first.keys() and PLAN_COST not in first.keys(), (
            "subgoals and cost only where the env has them"
        )


def test_on_the_quadratic_problem_pf_and_mppi_at_their_defaults_are_near_cem():
    env = QuadraticModelEnv(torch.tensor([3.0, -2.0]))
    costs = {}
    for name in ("pf", "cem", "mppi"):
        planner = PLANNERS[name](env)
        runs = []
        for seed in range(3):
            torch.manual_seed(seed)
            runs.append(env.final_cost(planner, torch.zeros(2), mpc_steps=10))
        costs[name] = sum(runs) / len(runs)
    assert costs["cem"] < 0.5, "CEM itself solves the problem"
    assert costs["pf"] <= 2 * costs["cem"] + 1e-3 and costs["mppi"] <= 2 * costs["cem"] + 1e-3, (
        costs
    )  # loose: the README has the figures
