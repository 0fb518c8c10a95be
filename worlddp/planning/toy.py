"""A plain model env to check planners on: ``QuadraticModelEnv``, x <- x + a with reward -||x - target||^2.

Any sum-of-rewards planner should drive x to the target; the planners' contract tests and
``benchmarks/planners_quadratic.py`` run on it beside TorchRL's own planners.
"""

from __future__ import annotations

import torch
import torch.nn as nn
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictSequential
from torchrl.data import Composite, Unbounded
from torchrl.envs.model_based import ModelBasedEnvBase

STATE = "x"


class _Move(nn.Module):
    def forward(self, x: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return x + action


class _NegativeSquaredDistance(nn.Module):
    def __init__(self, target: torch.Tensor):
        super().__init__()
        self.register_buffer("target", target)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return -(x - self.target).pow(2).sum(-1, keepdim=True)


class QuadraticModelEnv(ModelBasedEnvBase):
    """x (D,) <- x + a, reward -||x - target||^2; ``batch_size=()`` (any input batch works)."""

    def __init__(self, target: torch.Tensor):
        target = torch.as_tensor(target, dtype=torch.float32)
        model = TensorDictSequential(
            TensorDictModule(_Move(), in_keys=[STATE, "action"], out_keys=[STATE]),
            TensorDictModule(_NegativeSquaredDistance(target), in_keys=[STATE], out_keys=["reward"]),
        )
        super().__init__(model, batch_size=torch.Size([]))
        dim = target.shape[-1]
        self.observation_spec = Composite({STATE: Unbounded((dim,))})
        self.state_spec = Composite({STATE: Unbounded((dim,))})
        self.action_spec = Unbounded((dim,))
        self.reward_spec = Unbounded((1,))
        self.target = target

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        shape = tensordict.shape if tensordict is not None else self.batch_size
        out = TensorDict({STATE: torch.zeros(*shape, self.target.shape[-1])}, batch_size=shape)
        if tensordict is not None and STATE in tensordict.keys():
            out.set(STATE, tensordict.get(STATE))
        return out

    def final_cost(self, planner, start: torch.Tensor, mpc_steps: int) -> float:
        """||x - target||^2 after ``mpc_steps`` steps of receding-horizon control by ``planner`` from ``start``."""
        x = start.clone()
        for _ in range(mpc_steps):
            x = x + planner(TensorDict({STATE: x}, batch_size=x.shape[:-1]))["action"]
        return float((x - self.target).pow(2).sum(-1).mean())
