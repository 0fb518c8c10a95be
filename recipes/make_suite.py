"""Write an evaluation suite (start and goal states per episode) as a JSON manifest.

python recipes/make_suite.py task=cube-single suite=trajectory out=suites/cube-single.json
python recipes/make_suite.py task=scene-direct suite=trajectory play_seed=20011 out=suites/scene-direct-val.json
python recipes/make_suite.py task=cube-triple suite=layout episodes=50 seed=1000 out=suites/cube-triple.json
"""

from __future__ import annotations

from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

import worlddp  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from worlddp.data.trajectory_suite import TRAJECTORY_PLAY_SEED, trajectory_suite
from worlddp.envs import get_task
from worlddp.envs.suites import DEFAULT_SUITE_SEED, generate_suite

SUITES = ("trajectory", "layout")


@hydra.main(config_path="../conf", config_name="make_suite", version_base="1.3")
def main(cfg: DictConfig) -> Path:
    task = get_task(cfg.task, source="task=").name
    if cfg.suite not in SUITES:
        raise ValueError(f"suite={cfg.suite!r} is not one of {SUITES}")
    if cfg.suite == "trajectory":
        suite = trajectory_suite(
            task,
            cfg.episodes,
            offset=cfg.offset,
            play_seed=TRAJECTORY_PLAY_SEED if cfg.play_seed is None else cfg.play_seed,
            seed=0 if cfg.seed is None else cfg.seed,
        )
    else:
        suite = generate_suite(
            task, num_episodes=cfg.episodes, seed=DEFAULT_SUITE_SEED if cfg.seed is None else cfg.seed
        )
    out = Path(cfg.out) if cfg.out else Path(HydraConfig.get().runtime.output_dir) / f"{task}-{cfg.suite}.json"
    path = suite.save(out)
    print(f"wrote {cfg.episodes} {task} {cfg.suite} episodes to {path}")
    return path


if __name__ == "__main__":
    main()
