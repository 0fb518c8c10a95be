"""A recipe run directory: its saved config (``RUN/.hydra/config.yaml``), its checkpoint (``last.pt``) and
the check of which stage made it."""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import torch
from omegaconf import DictConfig, OmegaConf

CHECKPOINT = "last.pt"


def run_config(run: str | Path, stage: str | tuple[str, ...] | None = None) -> DictConfig:
    """The resolved Hydra config a recipe run saved (``RUN/.hydra/config.yaml``); with ``stage``, refused
    unless the run is a ``recipes/train.py`` run of that stage (or one of those stages)."""
    path = Path(run) / ".hydra" / "config.yaml"
    if not path.exists():
        raise FileNotFoundError(f"{run} is not a recipe run directory (no .hydra/config.yaml)")
    cfg = OmegaConf.load(path)
    wanted = (stage,) if isinstance(stage, str) else stage
    if wanted is not None and cfg.get("stage") not in wanted:
        kind = f"a stage={cfg.get('stage')} run" if cfg.get("stage") else "not a recipes/train.py run"
        raise ValueError(f"{run} is {kind}; pass a recipes/train.py run of stage={' or '.join(wanted)} there")
    return cfg


def save_run_config(cfg: DictConfig, run: Path) -> None:
    """Write ``RUN/.hydra/config.yaml`` (what ``run_config`` reads), atomically. Training recipes set
    ``hydra.output_subdir: null`` and save it here, once their inputs were checked."""
    path = Path(run) / ".hydra" / "config.yaml"
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".yaml.tmp")
    OmegaConf.save(cfg, tmp)
    tmp.replace(path)


def same_path(a: str | Path, b: str | Path) -> bool:
    """Whether two paths name the same file or directory (relative, absolute or through links)."""
    return Path(a).resolve() == Path(b).resolve()


def read_checkpoint(path: Path) -> dict:
    """A checkpoint written by the trainer, or an error that names the file and the fix."""
    try:
        return torch.load(path, map_location="cpu", weights_only=False)
    except (RuntimeError, EOFError, OSError, ValueError) as error:
        raise ValueError(
            f"{path} cannot be read ({type(error).__name__}: {str(error).splitlines()[0]}): it was cut short or is "
            "not a worlddp "
            "checkpoint; delete it to train this run from the start, or use another hydra.run.dir"
        ) from None


def load_run(run: str | Path, build: Callable, stage: str | None = None):
    """(config, model) of a finished recipe run: ``build(cfg)`` makes the model, ``last.pt`` fills it."""
    run, cfg = Path(run), run_config(run)
    checkpoint = run / CHECKPOINT
    if not checkpoint.exists():
        raise FileNotFoundError(f"{run} is not a finished {f'stage={stage} ' if stage else ''}run (no {CHECKPOINT})")
    if stage is not None and cfg.get("stage") != stage:
        raise ValueError(f"{run} is a stage={cfg.get('stage')} run, not stage={stage}")
    model = build(cfg)
    model.load_state_dict(read_checkpoint(checkpoint)["model"])
    return cfg, model.eval()
