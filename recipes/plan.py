"""Plan once between two frames of a held-out episode and look at it: time, cost, subgoals as masks.

python recipes/plan.py dynamics_run=runs/dynamics contact_run=runs/contact planner=pf
python recipes/plan.py dynamics_run=runs/dynamics contact_run=runs/contact planner=cem
"""

from __future__ import annotations

import json
from pathlib import Path

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

import worlddp  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from worlddp.eval.planning import plan_between_frames


@hydra.main(config_path="../conf", config_name="plan", version_base="1.3")
def main(cfg: DictConfig) -> dict:
    torch.set_num_threads(cfg.threads)
    out_dir = Path(HydraConfig.get().runtime.output_dir)
    metrics = plan_between_frames(cfg, out_dir)
    (out_dir / "plan.json").write_text(json.dumps(metrics, indent=1))
    print({k: round(v, 4) if isinstance(v, float) else v for k, v in metrics.items()})
    return metrics


if __name__ == "__main__":
    main()
