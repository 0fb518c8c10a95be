"""``Trainer``: the training loop every stage uses.

AdamW with a one-cycle cosine schedule, gradient clipping, a checkpoint every ``ckpt_every`` steps
(model, optimiser, schedule, step and every random generator the loop draws from), and ``resume=True``
continuing bit-for-bit from the last checkpoint. Scalars go to a TorchRL logger (CSV, or wandb offline
unless asked otherwise) and to a progress bar. Under ``torchrun`` the same loop is data-parallel
(``worlddp.train.distributed``): DDP over each rank's slice of the global batch, rank 0 alone logging,
evaluating and checkpointing.
"""

from __future__ import annotations

import importlib.util
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import torch
import torch.nn as nn
from omegaconf import DictConfig
from tensordict import TensorDictBase
from torch.nn.parallel import DistributedDataParallel
from tqdm import tqdm

from worlddp.runs.reading import CHECKPOINT, read_checkpoint, save_run_config
from worlddp.train.distributed import (
    DistributedContext,
    init_distributed,
    is_main_process,
    shard,
    training_device,
)


@dataclass(frozen=True)
class TrainConfig:
    """``lr`` is the one-cycle peak, reached after ``warmup_fraction`` of the steps, annealed by cosine
    to ``final_lr``; the cycle starts at ``lr / 25``."""

    steps: int = 1000
    lr: float = 1e-3
    final_lr: float = 1e-6
    weight_decay: float = 0.0
    betas: tuple[float, float] = (0.9, 0.999)
    warmup_fraction: float = 0.1
    grad_clip: float = 1.0
    ckpt_every: int = 500
    log_every: int = 10
    eval_every: int = 0  # 0: only at the end
    seed: int = 0
    bf16: bool = False  # bfloat16 autocast of the forward pass (parameters, optimiser and loss reduction stay float32)
    device: str = "cpu"  # cpu | cuda (under torchrun: each rank's GPU LOCAL_RANK); batches are sampled on the CPU

    def __post_init__(self):
        for name in ("steps", "ckpt_every", "log_every"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(f"train.{name}={value!r} must be a whole number >= 1")
        for name in ("lr", "final_lr", "weight_decay", "grad_clip"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value) or value < 0:
                raise ValueError(f"train.{name}={value!r} must be a finite number >= 0 (e.g. train.{name}=1e-4)")
        if self.lr == 0:
            raise ValueError("train.lr=0 would not train: give the one-cycle peak, e.g. train.lr=1e-3")


def model_device(model: nn.Module) -> torch.device:
    """Where ``model``'s parameters are (the trainer's device, once it has moved the model there)."""
    return next(model.parameters()).device


def make_logger(backend: str, out_dir: Path, experiment: str, mode: str = "offline"):
    """A TorchRL logger writing into ``out_dir``: ``csv``, ``wandb`` (``mode`` offline by default) or none
    (always none on the ranks > 0 of a distributed run: rank 0 logs)."""
    if backend in ("", "none", None) or not is_main_process():
        return None
    from torchrl.record.loggers import get_logger

    kwargs = {}
    if backend == "wandb":
        if importlib.util.find_spec("wandb") is None:
            raise ImportError(
                "logger.backend=wandb needs wandb: pip install 'worlddp[wandb]' (or logger.backend=csv, which needs "
                "nothing)"
            )
        os.environ.setdefault("WANDB_MODE", mode)
        kwargs["wandb_kwargs"] = {"mode": mode, "project": "worlddp", "dir": str(out_dir)}
    return get_logger(backend, logger_name=str(out_dir), experiment_name=experiment, **kwargs)


def _to_device(batch, device: torch.device):
    """A batch (a TensorDict, a tensor or a dict of them) on ``device``."""
    if isinstance(batch, dict):
        return {key: _to_device(value, device) for key, value in batch.items()}
    return batch.to(device)


class _LossForward(nn.Module):
    """``forward(batch) = loss_fn(model, batch)``: the unit DistributedDataParallel wraps."""

    def __init__(self, model: nn.Module, loss_fn: Callable):
        super().__init__()
        self.model, self.loss_fn = model, loss_fn

    def forward(self, batch):
        return self.loss_fn(self.model, batch)


class Trainer:
    """Trains ``model`` on batches from ``sample()`` with ``loss_fn(model, batch) -> {"loss": ..., ...}``.

    Args:
        model: the module to train (its parameters with ``requires_grad``).
        loss_fn: returns a dict with the differentiable ``loss`` and any detached scalars to log.
        sample: returns the next batch; ``generator`` is the torch generator it must draw from.
        generator: the sampling generator (saved in checkpoints so that resumed runs see the same batches).
        out_dir: where ``last.pt`` and the logs go.
        evaluate: optional ``evaluate(step) -> dict`` of scalars, every ``eval_every`` steps and at the end.
        after_step: optional ``after_step(model)`` after each optimiser step (e.g. an EMA update; its state
            must live in the model's state dict to survive a resume).
        distributed: the process group (default: ``init_distributed()``, from torchrun's environment).

    The model moves to ``cfg.device`` and every batch follows it; ``evaluate`` runs with the model there
    (``model_device(model)`` tells where, for its own tensors).
    """

    def __init__(
        self,
        model: nn.Module,
        loss_fn: Callable[[nn.Module, TensorDictBase], dict],
        sample: Callable[[], TensorDictBase],
        generator: torch.Generator,
        cfg: TrainConfig,
        out_dir: str | Path,
        logger=None,
        evaluate: Callable[[int], dict] | None = None,
        after_step: Callable[[nn.Module], None] | None = None,
        distributed: DistributedContext | None = None,
    ):
        self.model, self.loss_fn, self.sample, self.generator = model, loss_fn, sample, generator
        self.dist = distributed or init_distributed(cfg.device)
        self.device = training_device(cfg.device, self.dist)
        model.to(self.device)
        self.after_step = after_step
        self.cfg, self.out_dir, self.logger, self.evaluate = cfg, Path(out_dir), logger, evaluate
        params = [p for p in model.parameters() if p.requires_grad]
        self.optimizer = torch.optim.AdamW(params, lr=cfg.lr, betas=cfg.betas, weight_decay=cfg.weight_decay)
        warmup = cfg.warmup_fraction
        if cfg.steps > 2 and math.isclose(warmup * cfg.steps, 1.0):  # OneCycleLR divides by (warmup steps - 1)
            warmup = 2 / cfg.steps
        self.scheduler = torch.optim.lr_scheduler.OneCycleLR(
            self.optimizer,
            max_lr=cfg.lr,
            total_steps=cfg.steps,
            pct_start=warmup,
            anneal_strategy="cos",
            div_factor=25.0,
            final_div_factor=cfg.lr / 25.0 / cfg.final_lr,
        )
        self.step = 0

    # --------------------------------------------------------------------------------- checkpoints
    def state_dict(self) -> dict:
        return {
            "model": self.model.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "scheduler": self.scheduler.state_dict(),
            "step": self.step,
            "generator": self.generator.get_state(),
            "torch_rng": torch.get_rng_state(),
        } | ({"cuda_rng": torch.cuda.get_rng_state(self.device)} if self.device.type == "cuda" else {})

    def save(self) -> Path:
        self.out_dir.mkdir(parents=True, exist_ok=True)
        path = self.out_dir / CHECKPOINT
        tmp = path.with_name(path.name + ".tmp")
        torch.save(self.state_dict(), tmp)
        os.replace(tmp, path)  # a kill mid-save leaves the previous checkpoint
        return path

    def load(self, path: str | Path) -> None:
        state = read_checkpoint(Path(path))
        self.model.load_state_dict(state["model"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.scheduler.load_state_dict(state["scheduler"])
        self.step = state["step"]
        self.generator.set_state(state["generator"])
        torch.set_rng_state(state["torch_rng"])
        if self.device.type == "cuda" and "cuda_rng" in state:
            torch.cuda.set_rng_state(state["cuda_rng"], self.device)

    # ------------------------------------------------------------------------------------------ loop
    def _log(self, scalars: dict) -> None:
        if self.logger is not None and self.dist.is_main:
            for name, value in scalars.items():
                self.logger.log_scalar(name, float(value), step=self.step)

    def fit(self, resume: bool = False, progress: bool = True, run_config: DictConfig | None = None) -> dict:
        """Train to ``cfg.steps``; with ``resume`` continue from ``out_dir/last.pt`` when it exists. The
        recipe's ``run_config`` is saved as the run's config once the checkpoint was read, so a start
        that fails leaves the run directory as it was."""
        checkpoint = self.out_dir / CHECKPOINT
        if resume and checkpoint.exists():
            self.load(checkpoint)
        elif checkpoint.exists():
            raise FileExistsError(
                f"{checkpoint} exists: pass resume=true to continue that run, or choose another hydra.run.dir"
            )
        else:
            torch.manual_seed(self.cfg.seed)
        if run_config is not None and self.dist.is_main:
            save_run_config(run_config, self.out_dir)
        if self.dist.rank > 0:  # its own noise (dropout, diffusion) stream; rank 0 keeps the checkpointed one
            torch.manual_seed(self.cfg.seed + 7919 * self.dist.rank + self.step)
        self.model.train()
        forward = _LossForward(self.model, self.loss_fn)
        if self.dist.enabled:
            forward = DistributedDataParallel(
                forward, device_ids=[self.device.index] if self.device.type == "cuda" else None
            )
        metrics: dict = {}
        bar = tqdm(total=self.cfg.steps, initial=self.step, desc="train", disable=not progress or not self.dist.is_main)
        while self.step < self.cfg.steps:
            batch = _to_device(
                shard(self.sample(), self.dist), self.device
            )  # every rank draws the global batch, trains on its slice
            with torch.autocast(device_type=self.device.type, dtype=torch.bfloat16, enabled=self.cfg.bf16):
                terms = forward(batch)
            self.optimizer.zero_grad(set_to_none=True)
            terms["loss"].backward()
            if self.cfg.grad_clip:
                nn.utils.clip_grad_norm_(self.model.parameters(), self.cfg.grad_clip)
            self.optimizer.step()
            self.scheduler.step()
            if self.after_step is not None:
                self.after_step(self.model)
            self.step += 1
            bar.update(1)
            if self.step % self.cfg.log_every == 0 or self.step == self.cfg.steps:
                scalars = {k: float(v.detach()) for k, v in terms.items()} | {"lr": self.scheduler.get_last_lr()[0]}
                self._log({f"train/{k}": v for k, v in scalars.items()})
                bar.set_postfix(loss=f"{scalars['loss']:.4f}")
            if not self.dist.is_main:
                continue
            if (
                self.evaluate
                and self.cfg.eval_every
                and self.step % self.cfg.eval_every == 0
                and self.step < self.cfg.steps
            ):
                self._log({f"val/{k}": v for k, v in self._evaluate().items()})
            if self.step % self.cfg.ckpt_every == 0 or self.step == self.cfg.steps:
                self.save()
        bar.close()
        if self.evaluate and self.dist.is_main:
            metrics = self._evaluate()
            self._log({f"val/{k}": v for k, v in metrics.items()})
        return metrics

    def _evaluate(self) -> dict:
        self.model.eval()
        with torch.no_grad():
            out = self.evaluate(self.step)
        self.model.train()
        return out
