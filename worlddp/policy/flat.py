"""Batched policy state: reading entries with the tensordict's batch dims flattened and writing them back,
and a clock that waits for the device."""

from __future__ import annotations

import time

import torch
from tensordict import TensorDictBase


def synced_clock(device: torch.device) -> float:
    """``time.perf_counter()`` once the work queued on ``device`` is done (CUDA kernels run asynchronously)."""
    if device.type == "cuda":
        torch.cuda.synchronize(device)
    return time.perf_counter()


def flat_reader(tensordict: TensorDictBase):
    """``read(key)``: the entry with the tensordict's batch dims flattened, (*lead, ...) -> (B, ...)."""
    lead = len(tensordict.batch_size)

    def read(key) -> torch.Tensor:
        value = tensordict.get(key)
        return value.reshape(-1, *value.shape[lead:])

    return read


def write_flat(tensordict: TensorDictBase, values: dict) -> None:
    """Set (B, ...) values back with the tensordict's batch dims, (B, ...) -> (*lead, ...)."""
    for key, value in values.items():
        tensordict.set(key, value.reshape(*tensordict.batch_size, *value.shape[1:]))
