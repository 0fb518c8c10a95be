"""Train one stage of WorldDP on the shared trainer.

python recipes/train.py stage=oce data=data/cube-single rendition=64px-fast backbone=pixels
python recipes/train.py stage=dynamics data=data/cube-single slots=NAME train.lr=1e-4 train.final_lr=1e-7
python recipes/train.py stage=policy data=data/cube-single slots=NAME train.lr=1e-4 train.weight_decay=1e-6
    batch_size=48
python recipes/train.py stage=oce data=... hydra.run.dir=RUN resume=true   # continue RUN bit-for-bit
python recipes/train.py stage=lewm data=data/cube-single rendition=64px-fast lewm.image_size=64 lewm.patch_size=8
python recipes/train.py stage=subgoals data=data/cube-single slots=NAME       # HECRL*'s subgoal generator
python recipes/train.py stage=pixel_decoder data=data/cube-single slots=NAME  # states -> images, for pictures
torchrun --nproc_per_node=2 recipes/train.py stage=dynamics ... threads=1     # data-parallel (DDP), same global batch
"""

from __future__ import annotations

from pathlib import Path

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

import worlddp  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from worlddp.train.baseline_stages import train_lewm, train_subgoals
from worlddp.train.oce_stage import train_oce
from worlddp.train.pixel_decoder_stage import train_pixel_decoder
from worlddp.train.policy_stage import train_policy
from worlddp.train.world_model_stage import train_contact, train_dynamics

STAGES = {
    "oce": train_oce,
    "dynamics": train_dynamics,
    "contact": train_contact,
    "policy": train_policy,
    "lewm": train_lewm,
    "subgoals": train_subgoals,
    "pixel_decoder": train_pixel_decoder,
}


@hydra.main(config_path="../conf", config_name="train", version_base="1.3")
def main(cfg: DictConfig) -> dict:
    if cfg.stage not in STAGES:
        raise ValueError(f"stage={cfg.stage!r} is not one of {', '.join(STAGES)}")
    torch.set_num_threads(cfg.threads)
    torch.set_flush_denormal(True)  # saturated masks otherwise slow the CPU down ~5x
    torch.manual_seed(cfg.train.seed)  # the model's initial weights (the trainer reseeds its own streams)
    metrics = STAGES[cfg.stage](cfg, Path(HydraConfig.get().runtime.output_dir))
    if torch.distributed.is_initialized():
        torch.distributed.destroy_process_group()
    print({k: round(v, 4) if isinstance(v, float) else v for k, v in metrics.items()})
    return metrics


if __name__ == "__main__":
    main()
