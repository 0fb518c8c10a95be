"""Policies that act in the task envs: the diffusion-policy chunk executor (and, with its issue, the
hierarchical WorldDP policy)."""

from worlddp.policy.encoder import SlotEncoder, load_slot_encoder
from worlddp.policy.executor import ChunkExecutor
from worlddp.policy.loading import TrainedPolicy, load_trained_policy

__all__ = ["SlotEncoder", "load_slot_encoder", "ChunkExecutor", "TrainedPolicy", "load_trained_policy"]
