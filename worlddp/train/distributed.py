"""Data-parallel training under ``torchrun``: the process group, and each rank's share of a batch.

``torchrun --nproc_per_node=N recipes/train.py ...`` starts N copies of the recipe; ``init_distributed``
joins them (gloo on CPU, NCCL with ``train.device=cuda``, each rank on GPU ``LOCAL_RANK``) and the
``Trainer`` wraps its loss in ``DistributedDataParallel``. Every rank draws the same global batch from
the replay buffer (the sampling generator is seeded alike and saved in the checkpoint) and trains on its
contiguous slice of it, so N ranks see exactly the batches of one process with the same global
``batch_size`` and the averaged gradients equal the single-process gradient of the whole batch. Rank 0
alone logs, evaluates and writes checkpoints; every rank reads the checkpoint on resume.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import torch
import torch.distributed as dist
from tensordict import TensorDictBase

DEVICES = ("cpu", "cuda")


@dataclass(frozen=True)
class DistributedContext:
    rank: int = 0
    world_size: int = 1
    local_rank: int = 0  # the rank on this machine: its GPU

    @property
    def enabled(self) -> bool:
        return self.world_size > 1

    @property
    def is_main(self) -> bool:
        return self.rank == 0


def init_distributed(device: str = "cpu") -> DistributedContext:
    """The process group of a ``torchrun`` launch (``WORLD_SIZE`` > 1), or a single-process context;
    NCCL when the ranks train on ``cuda``, gloo on the CPU."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world == 1:
        return DistributedContext()
    if not dist.is_initialized():
        dist.init_process_group("nccl" if device == "cuda" else "gloo")
    return DistributedContext(dist.get_rank(), dist.get_world_size(), int(os.environ.get("LOCAL_RANK", "0")))


def training_device(device: str, ctx: DistributedContext) -> torch.device:
    """The CPU, or (``device="cuda"``) this rank's GPU, ``cuda:LOCAL_RANK``, made the current one."""
    if device not in DEVICES:
        raise ValueError(f"train.device={device!r} is not one of {', '.join(DEVICES)}")
    if device == "cpu":
        return torch.device("cpu")
    if torch.cuda.device_count() <= ctx.local_rank:
        raise RuntimeError(
            f"train.device=cuda but rank {ctx.rank} sees {torch.cuda.device_count()} GPUs (it needs GPU "
            f"{ctx.local_rank}): "
            "train.device=cpu, or at most one process per GPU"
        )
    torch.cuda.set_device(ctx.local_rank)
    return torch.device("cuda", ctx.local_rank)


def shard(batch: TensorDictBase, ctx: DistributedContext) -> TensorDictBase:
    """This rank's contiguous slice of a global batch (leading dimension)."""
    if not ctx.enabled:
        return batch
    size = batch.shape[0]
    if size % ctx.world_size:
        raise ValueError(f"batch_size={size} is not divisible by the {ctx.world_size} processes: make it a multiple")
    per = size // ctx.world_size
    return batch[ctx.rank * per : (ctx.rank + 1) * per]


def is_main_process() -> bool:
    """Rank 0 of a torchrun launch, or a plain process: the one that writes logs, metrics and figures."""
    return int(os.environ.get("RANK", "0")) == 0
