"""TorchRL collectors by backend, the one way play collection and evaluation run their workers.

``backend``:

* ``process`` (default): the caller's process for one worker, TorchRL's ``MultiSyncCollector`` of local
  processes for more;
* ``distributed``: TorchRL's ``DistributedCollector`` over ``torch.distributed`` (gloo), synchronous, one
  collector process per worker; ``launcher="mp"`` starts them on this machine, ``launcher="submitit"``
  (with ``slurm_kwargs``) as Slurm jobs — pass either through ``options``;
* ``ray``: TorchRL's ``RayCollector`` (``pip install -e ".[distributed]"``), options as its own.

Every worker yields whole episodes (``frames_per_worker`` is one episode) and the callers identify
episodes by an index key, so the layout of a batch does not matter: the outputs do not depend on the
backend or on the number of workers. Each worker (and a lone in-process one) runs one torch thread.
"""

from __future__ import annotations

import socket
from collections.abc import Callable, Sequence

import torch

BACKENDS = ("process", "distributed", "ray")


class OneThread:
    """An env constructor that first sets its process to one torch thread (picklable)."""

    def __init__(self, make_env: Callable):
        self.make_env = make_env

    def __call__(self):
        torch.set_num_threads(1)
        return self.make_env()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("", 0))
        return s.getsockname()[1]


def make_collector(
    env_fns: Sequence[Callable],
    *,
    frames_per_worker: int,
    rounds: int,
    backend: str = "process",
    policy=None,
    policy_factory: Callable | None = None,
    policy_device: str | torch.device | None = None,
    options: dict | None = None,
    **collector_kwargs,
):
    """A synchronous collector of ``len(env_fns)`` workers, each yielding ``frames_per_worker`` frames per
    batch for ``rounds`` batches. ``policy_device``: where the policy runs (the envs and the batches stay
    on the CPU; the collector moves the data both ways). ``collector_kwargs`` go to each worker's
    collector, ``options`` to the backend's collector class."""
    if backend not in BACKENDS:
        raise ValueError(f"backend={backend!r} is not one of {', '.join(BACKENDS)}")
    workers = len(env_fns)
    env_fns = [OneThread(fn) for fn in env_fns]
    devices = (
        dict(policy_device=policy_device, env_device="cpu", storing_device="cpu") if policy_device is not None else {}
    )
    frames = dict(frames_per_batch=frames_per_worker * workers, total_frames=frames_per_worker * workers * rounds)
    chosen = dict(policy_factory=policy_factory) if policy_factory is not None else dict(policy=policy)
    options = dict(options or {})
    if backend == "process":
        from torchrl.collectors import Collector, MultiSyncCollector

        if workers == 1:
            return Collector(env_fns[0], **chosen, **frames, **devices, **collector_kwargs, **options)
        return MultiSyncCollector(
            env_fns, **chosen, **frames, **devices, num_sub_threads=1, **collector_kwargs, **options
        )
    if backend == "distributed":
        from torchrl.collectors.distributed import DistributedCollector

        options = {"launcher": "mp", "tcp_port": _free_port()} | options
        return _ClosingProcessGroup(
            DistributedCollector(
                env_fns, **chosen, **frames, **devices, sync=True, collector_kwargs=collector_kwargs, **options
            )
        )
    try:
        import ray  # noqa: F401
    except ImportError as error:
        raise ImportError('backend=ray needs Ray: pip install -e ".[distributed]" (or pip install ray)') from error
    from torchrl.collectors.distributed import RayCollector

    return RayCollector(env_fns, **chosen, **frames, **devices, sync=True, collector_kwargs=collector_kwargs, **options)


class _ClosingProcessGroup:
    """A ``DistributedCollector`` whose ``shutdown`` also ends the process group it opened in this
    process (TorchRL leaves it open, and a second collector could not start)."""

    def __init__(self, collector):
        self.collector = collector

    def __iter__(self):
        return iter(self.collector)

    def shutdown(self) -> None:
        self.collector.shutdown()
        if torch.distributed.is_initialized():
            torch.distributed.destroy_process_group()
