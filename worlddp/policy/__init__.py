"""Policies that act in the task envs: the diffusion-policy chunk executor, the hierarchical WorldDP policy
and the chunk MPC (trained ones come from ``worlddp.runs.loaders``)."""

from worlddp.policy.executor import ChunkExecutor
from worlddp.policy.trained import TrainedPolicy

__all__ = ["ChunkExecutor", "TrainedPolicy"]
