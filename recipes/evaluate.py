"""Evaluate a method over an episode suite: metrics.json, results.md and episode GIFs in the run dir.

    python recipes/evaluate.py task=cube-single method=worlddp planner=pf policy_run=runs/policy \
        dynamics_run=runs/dynamics contact_run=runs/contact
    python recipes/evaluate.py task=cube-single method=dp policy_run=runs/policy suite=play
    python recipes/evaluate.py -m method=worlddp,dp planner=pf,cem ...     # then recipes/report.py
    python recipes/evaluate.py -m row=worlddp,wo_pf,wo_cp,dp40,dinowm runs=PIPELINE_DIR   # the paper's rows
    python recipes/evaluate.py ... device=cuda workers=4 collector.backend=distributed  # GPU policies, 4 workers
"""

from __future__ import annotations

import json
from pathlib import Path

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

import worlddp  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from worlddp.eval.harness import evaluate_method
from worlddp.eval.methods import build_method, episode_budget, episode_suite
from worlddp.eval.report import results_markdown


@hydra.main(config_path="../conf", config_name="evaluate", version_base="1.3")
def main(cfg: DictConfig) -> dict:
    torch.set_num_threads(cfg.threads)
    out_dir = Path(HydraConfig.get().runtime.output_dir)
    method = build_method(cfg)
    suite = episode_suite(cfg, cfg.task)
    budget = episode_budget(cfg, suite)
    metrics = evaluate_method(
        method,
        suite,
        budget,
        out_dir,
        workers=cfg.workers,
        seed=cfg.seed,
        videos=cfg.videos,
        device=cfg.device,
        backend=cfg.collector.backend,
        options=OmegaConf.to_container(cfg.collector.options, resolve=True),
    )
    metrics |= {"suite": suite.source or str(cfg.suite), "suite_kind": suite.kind}
    (out_dir / "metrics.json").write_text(json.dumps(metrics, indent=1))
    (out_dir / "results.md").write_text(results_markdown(metrics))
    print(results_markdown(metrics))
    return metrics


if __name__ == "__main__":
    main()
