"""State pass of the play data: OGBench oracles through TorchRL collectors into a dataset directory.

python recipes/collect.py task=cube-single episodes=100 episode_len=200 workers=2 out=data/cube-single
python recipes/collect.py ... workers=4 collector.backend=distributed   # TorchRL's DistributedCollector
python recipes/collect.py task=cube-single episodes=300 seed=1 oracle=replay replay_from=data/cube-single \
    out=data/cube-single-replay   # play's recorded actions from other starts (the world model's counterfactuals)
"""

from __future__ import annotations

from pathlib import Path

import hydra
from omegaconf import DictConfig, OmegaConf

import worlddp  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from worlddp.data.collect import CollectionConfig, collect


@hydra.main(config_path="../conf", config_name="collect", version_base="1.3")
def main(cfg: DictConfig) -> dict:
    config = CollectionConfig(
        task=cfg.task,
        episodes=cfg.episodes,
        episode_len=cfg.episode_len,
        seed=cfg.seed,
        oracle=cfg.oracle,
        noise=cfg.noise,
        replay_from=None if cfg.replay_from is None else str(Path(cfg.replay_from).resolve()),
    )
    options = OmegaConf.to_container(cfg.collector.options, resolve=True)
    card = collect(cfg.out, config, workers=cfg.workers, backend=cfg.collector.backend, options=options)
    print(f"{cfg.out}: {card['counts']}")
    return card


if __name__ == "__main__":
    main()
