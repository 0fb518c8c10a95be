"""State pass of the play data: OGBench oracles through TorchRL collectors into a dataset directory.

python recipes/collect.py task=cube-single episodes=100 episode_len=200 workers=2 out=data/cube-single
python recipes/collect.py ... workers=4 collector.backend=distributed   # TorchRL's DistributedCollector
python recipes/collect.py task=cube-single episodes=300 seed=1 oracle=replay replay_from=data/cube-single \
    out=data/cube-single-replay   # play's recorded actions from other starts (the world model's counterfactuals)
python recipes/collect.py task=cube-single episodes=150 episode_len=198 oracle=planner starts_from=RUN/data \
    dynamics_run=RUN/dynamics contact_run=RUN/contact planner.optim_steps=10 planner.running_cost=true \
    planner.real_latents=true out=data/cube-single-plans   # the world model's own plans, played for real
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import hydra
from omegaconf import DictConfig, OmegaConf

import worlddp  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from worlddp.data.collect import CollectionConfig, collect
from worlddp.data.play_policy import PLANNER
from worlddp.planning import PlannerConfig
from worlddp.runs.loaders import planner_play_factory


def _absolute(path) -> str | None:
    return None if path is None else str(Path(path).resolve())


def _planner_from(cfg: DictConfig) -> dict | None:
    """oracle=planner: the world model and the planner settings, as the dataset's card records them."""
    if cfg.oracle != PLANNER:
        return None
    if cfg.dynamics_run is None:
        raise ValueError("oracle=planner plays a world model's plans: pass dynamics_run=RUN/dynamics")
    planner = PlannerConfig.from_config(cfg.planner)
    return {
        "dynamics_run": _absolute(cfg.dynamics_run),
        "contact_run": _absolute(cfg.contact_run),
        "planner": dataclasses.asdict(planner),
    }


@hydra.main(config_path="../conf", config_name="collect", version_base="1.3")
def main(cfg: DictConfig) -> dict:
    config = CollectionConfig(
        task=cfg.task,
        episodes=cfg.episodes,
        episode_len=cfg.episode_len,
        seed=cfg.seed,
        oracle=cfg.oracle,
        noise=cfg.noise,
        replay_from=_absolute(cfg.replay_from),
        starts_from=_absolute(cfg.starts_from),
        goal_offset=cfg.goal_offset,
        planner_from=_planner_from(cfg),
    )
    options = OmegaConf.to_container(cfg.collector.options, resolve=True)
    factory = planner_play_factory(config) if config.oracle == PLANNER else None
    card = collect(
        cfg.out, config, workers=cfg.workers, backend=cfg.collector.backend, options=options, policy_factory=factory
    )
    print(f"{cfg.out}: {card['counts']}")
    return card


if __name__ == "__main__":
    main()
