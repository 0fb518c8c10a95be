"""Gather evaluation runs into one table in the paper's layout (report.md) and a bar chart (report.png).

python recipes/report.py runs='[multirun/2026-12-13/10-00-00]'
"""

from __future__ import annotations

from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from worlddp.eval.report import write_report


@hydra.main(config_path="../conf", config_name="report", version_base="1.3")
def main(cfg: DictConfig) -> str:
    text = write_report([Path(p) for p in cfg.runs], Path(HydraConfig.get().runtime.output_dir))
    print(text)
    return text


if __name__ == "__main__":
    main()
