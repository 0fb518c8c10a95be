"""The whole WorldDP pipeline in one directory: play data -> OCE -> world model -> contact -> policy ->
evaluation of WorldDP (each planner) and DP -> report.md. Rerun the same command to resume.

    python recipes/pipeline.py                                     # experiment=tiny (cube-single, CPU)
    python recipes/pipeline.py experiment=paper-cube-single dry_run=true
    python recipes/pipeline.py experiment=paper-cube-single experiment.weights=/path/dinov2_vits14_pretrain.pth
"""

from __future__ import annotations

from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

import worlddp  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from worlddp.pipeline.dry_run import dry_run
from worlddp.pipeline.report import write_pipeline_report
from worlddp.pipeline.stages import run_pipeline


@hydra.main(config_path="../conf", config_name="pipeline", version_base="1.3")
def main(cfg: DictConfig) -> None:
    if cfg.dry_run:
        dry_run(cfg.experiment)
        return
    root = Path(HydraConfig.get().runtime.output_dir)
    run_pipeline(cfg.experiment, root, python=cfg.python, device=cfg.device, launch=cfg.launch)
    print(f"report: {write_pipeline_report(root, cfg.experiment.name)}")


if __name__ == "__main__":
    main()
