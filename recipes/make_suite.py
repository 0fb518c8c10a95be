"""Write a seeded evaluation suite (start and goal states per episode) as a JSON manifest.

    python recipes/make_suite.py task=cube-triple episodes=50 seed=1000 out=suites/cube-triple.json
"""

from __future__ import annotations

from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

import worlddp  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from worlddp.envs import generate_suite, get_task


@hydra.main(config_path="../conf", config_name="make_suite", version_base="1.3")
def main(cfg: DictConfig) -> Path:
    task = get_task(cfg.task, source="task=").name
    out = Path(cfg.out) if cfg.out else Path(HydraConfig.get().runtime.output_dir) / f"{task}.json"
    path = generate_suite(task, num_episodes=cfg.episodes, seed=cfg.seed).save(out)
    print(f"wrote {cfg.episodes} {task} episodes (seed {cfg.seed}) to {path}")
    return path


if __name__ == "__main__":
    main()
