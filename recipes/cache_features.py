"""Compute the frozen backbone's patch features of every frame of a rendition, once, into the dataset.

python recipes/cache_features.py data=data/cube-single rendition=64px-fast backbone=pixels
"""

from __future__ import annotations

import hydra
from omegaconf import DictConfig

import worlddp  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from worlddp.data.features import cache_features
from worlddp.modules.backbones import make_backbone


@hydra.main(config_path="../conf", config_name="cache_features", version_base="1.3")
def main(cfg: DictConfig):
    backbone = make_backbone(cfg.backbone.name, cfg.backbone.patch_size, cfg.backbone.weights)
    directory = cache_features(cfg.data, cfg.rendition, backbone, batch_size=cfg.batch_size, device=cfg.device)
    print(f"features cached in {directory}")
    return directory


if __name__ == "__main__":
    main()
