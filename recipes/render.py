"""Render pass of the play data: pixels and entity-label maps of every stored frame.

python recipes/render.py data=data/cube-single image_size=64 look=fast workers=2
"""

from __future__ import annotations

import hydra
from omegaconf import DictConfig

import worlddp  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from worlddp.data.render import render


@hydra.main(config_path="../conf", config_name="render", version_base="1.3")
def main(cfg: DictConfig) -> dict:
    rendition = render(cfg.data, image_size=cfg.image_size, look=cfg.look, workers=cfg.workers)
    print(f"{cfg.data}: {len(rendition['done_slots'])} episodes rendered at {cfg.image_size} px, {cfg.look} look")
    return rendition


if __name__ == "__main__":
    main()
