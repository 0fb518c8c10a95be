"""Write the trained OCE's slots of every frame into the dataset, for the later stages.

    python recipes/encode.py data=data/cube-single run=outputs/oce-run
"""

from __future__ import annotations

import hydra
import torch
from omegaconf import DictConfig

import worlddp  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from worlddp.data.slots import encode_slots


@hydra.main(config_path="../conf", config_name="encode", version_base="1.3")
def main(cfg: DictConfig):
    torch.set_num_threads(1)
    directory = encode_slots(cfg.data, cfg.run, batch_size=cfg.batch_size)
    print(f"slots written to {directory}")
    return directory


if __name__ == "__main__":
    main()
