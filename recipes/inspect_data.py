"""Look at a play dataset: counts per split, a grid of random frames with their masks, and how often
the gripper touches each object.

    python recipes/inspect_data.py data=data/cube-single [rendition=64px-fast]
"""

from __future__ import annotations

from pathlib import Path

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

import worlddp  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from worlddp.data import keys as dk
from worlddp.data.dataset import PlayData
from worlddp.data.storage import RENDITIONS
from worlddp.envs import get_task, keys
from worlddp.figures import bar_chart, frame_grid


@hydra.main(config_path="../conf", config_name="inspect_data", version_base="1.3")
def main(cfg: DictConfig) -> dict:
    out = Path(HydraConfig.get().runtime.output_dir)
    renditions = sorted(p.name for p in (Path(cfg.data) / RENDITIONS).glob("*"))
    rendition = cfg.rendition or (renditions[0] if renditions else None)
    data = PlayData(cfg.data, rendition=rendition)
    spec = get_task(data.task)
    counts = {split: len(data.slots(split)) for split in ("train", "val")}
    print(f"{cfg.data}: task {data.task}, {len(data)} frames, episodes of {data.episode_len} steps")
    for split, episodes in counts.items():
        print(f"  {split}: {episodes} episodes, {episodes * data.episode_len} frames")
    touched = data.contact_frequency().tolist()
    for name, value in zip(spec.objects, touched):
        print(f"  gripper touches {name}: {100 * value:.1f} % of frames")
    moved = data.cube_move_frequency(cfg.move_gap, cfg.move_threshold)
    print(f"  a cube moves > {100 * cfg.move_threshold:.0f} cm in {100 * moved:.1f} % of {cfg.move_gap}-step moves")
    bar_chart(f"{data.task}: frames with gripper contact", list(spec.objects), touched).save(out / "contact.png")
    if rendition is None:
        print("  no rendition yet: run recipes/render.py for the frame grid")
    else:
        buffer = data.frames(cfg.frames, split="all")
        buffer.set_rng(torch.Generator().manual_seed(cfg.seed))
        batch = buffer.sample()
        captions = [
            f"ep {e} t {t}" for e, t in zip(batch[dk.EPISODE].squeeze(-1).tolist(), batch[dk.STEP].squeeze(-1).tolist())
        ]
        grid = frame_grid(
            batch[keys.PIXELS].numpy(),
            batch[dk.ENTITY_LABELS].numpy(),
            captions,
            scale=max(1, 96 // batch[keys.PIXELS].shape[-1]),
        )
        grid.save(out / "frames.png")
    print(f"wrote {out / 'contact.png'}" + ("" if rendition is None else f" and {out / 'frames.png'}"))
    return {"counts": counts, "contact": dict(zip(spec.objects, touched)), "cube_moves": moved}


if __name__ == "__main__":
    main()
