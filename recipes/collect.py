"""State pass of the play data: OGBench oracles through TorchRL collectors into a dataset directory.

    python recipes/collect.py task=cube-single episodes=100 episode_len=200 workers=2 out=data/cube-single
"""

from __future__ import annotations

import hydra
from omegaconf import DictConfig

import worlddp  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from worlddp.data.collect import CollectionConfig, collect


@hydra.main(config_path="../conf", config_name="collect", version_base="1.3")
def main(cfg: DictConfig) -> dict:
    config = CollectionConfig(
        task=cfg.task, episodes=cfg.episodes, episode_len=cfg.episode_len, seed=cfg.seed, oracle=cfg.oracle, noise=cfg.noise
    )
    card = collect(cfg.out, config, workers=cfg.workers)
    print(f"{cfg.out}: {card['counts']}")
    return card


if __name__ == "__main__":
    main()
