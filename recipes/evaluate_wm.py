"""Evaluate a trained world model: open-loop error vs. copying, contact AUROC, and a rollout picture.

python recipes/evaluate_wm.py dynamics_run=runs/dynamics contact_run=runs/contact
python recipes/evaluate_wm.py dynamics_run=runs/dynamics data=data/cube-single-replay   # on action replay
"""

from __future__ import annotations

import json
from pathlib import Path

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

import worlddp  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from worlddp.eval.world_model import evaluate_world_model


@hydra.main(config_path="../conf", config_name="evaluate_wm", version_base="1.3")
def main(cfg: DictConfig) -> dict:
    torch.set_num_threads(1)
    out_dir = Path(HydraConfig.get().runtime.output_dir)
    metrics = evaluate_world_model(
        cfg.dynamics_run,
        cfg.contact_run,
        out_dir,
        cfg.batch_size,
        cfg.planner_gap,
        cfg.planner_horizon,
        cfg.decoder_run,
        cfg.data,
    )
    (out_dir / "metrics.json").write_text(json.dumps(metrics, indent=1))
    print({k: round(v, 4) if isinstance(v, float) else v for k, v in metrics.items()})
    return metrics


if __name__ == "__main__":
    main()
