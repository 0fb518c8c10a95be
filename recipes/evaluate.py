"""Evaluate a method over an episode suite and write metrics.json and results.md.

    python recipes/evaluate.py method=dp policy_run=runs/policy suite=play episodes=50
"""

from __future__ import annotations

import json
from pathlib import Path

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

import worlddp  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from worlddp.eval.dp_baseline import evaluate_dp

METHODS = {"dp": evaluate_dp}


def results_table(metrics: dict) -> str:
    rows = [f"| {k} | {v:.3f} |" if isinstance(v, float) else f"| {k} | {v} |" for k, v in metrics.items() if k != "per_episode"]
    return "\n".join(["| metric | value |", "|---|---|", *rows]) + "\n"


@hydra.main(config_path="../conf", config_name="evaluate", version_base="1.3")
def main(cfg: DictConfig) -> dict:
    if cfg.method not in METHODS:
        raise ValueError(f"method={cfg.method!r} is not one of {', '.join(METHODS)}")
    torch.set_num_threads(cfg.threads)
    out_dir = Path(HydraConfig.get().runtime.output_dir)
    metrics = METHODS[cfg.method](cfg, out_dir)
    (out_dir / "metrics.json").write_text(json.dumps(metrics, indent=1))
    (out_dir / "results.md").write_text(results_table(metrics))
    print(results_table(metrics))
    return metrics


if __name__ == "__main__":
    main()
