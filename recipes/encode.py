"""Write per-frame states into the dataset for the later stages: the trained OCE's slots, the pooled
patch features of the frozen backbone (the patch-level baselines), or one normalised token per entity
from the privileged state (the entity-state track: no rendering).

    python recipes/encode.py data=data/cube-single run=outputs/oce-run
    python recipes/encode.py data=data/cube-single states=patches rendition=64px-fast pool=4 backbone=pixels
    python recipes/encode.py data=data/cube-single states=entities
    python recipes/encode.py data=data/cube-single-replay states=entities like=data/cube-single/slots/entities-...
"""

from __future__ import annotations

import hydra
import torch
from omegaconf import DictConfig

import worlddp  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from worlddp.data.entity_states import encode_entity_states
from worlddp.data.patch_states import encode_patch_states
from worlddp.data.slots import encode_slots
from worlddp.modules.backbones import make_backbone
from worlddp.runs.loaders import load_oce_run


@hydra.main(config_path="../conf", config_name="encode", version_base="1.3")
def main(cfg: DictConfig):
    torch.set_num_threads(1)
    if cfg.states == "slots":
        if cfg.run is None:
            raise ValueError("states=slots needs run=OCE_RUN (a finished recipes/train.py stage=oce run)")
        directory = encode_slots(cfg.data, cfg.run, load_oce_run(cfg.run), batch_size=cfg.batch_size, device=cfg.device)
    elif cfg.states == "patches":
        backbone = make_backbone(cfg.backbone.name, cfg.backbone.patch_size, cfg.backbone.weights)
        directory = encode_patch_states(cfg.data, cfg.rendition, backbone, cfg.pool, cfg.backbone.weights)
    elif cfg.states == "entities":
        directory = encode_entity_states(cfg.data, like=cfg.like)
    else:
        raise ValueError(f"states={cfg.states!r} is not one of slots, patches, entities")
    print(f"states written to {directory}")
    return directory


if __name__ == "__main__":
    main()
