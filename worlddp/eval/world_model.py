"""Evaluation of a trained world model: open-loop slot error against copying, contact AUROC, and a picture
of ground-truth frames beside the masks the OCE decoder reads from the predicted slots."""

from __future__ import annotations

from pathlib import Path

import torch

from worlddp.data.dataset import PlayData
from worlddp.data.slots import load_oce_run, open_slots, run_slot_card
from worlddp.envs import get_task, keys
from worlddp.eval.figures import rollout_sheet
from worlddp.modules.oce import SLOTS
from worlddp.train.trainer import load_run, run_config
from worlddp.train.world_model_stage import (
    build_contact_head,
    build_world_model,
    contact_aurocs,
    contact_inputs,
    fixed_batches,
    open_loop_errors,
    window_moves,
)

ROLLOUT_STEPS = 4


def evaluate_world_model(dynamics_run: str | Path, contact_run: str | Path | None, out_dir: Path, batch_size: int = 64) -> dict:
    dynamics_run = Path(dynamics_run)
    cfg = run_config(dynamics_run)
    slot_card = run_slot_card(cfg)
    _, model = load_run(dynamics_run, lambda c: build_world_model(c, slot_card), "dynamics")
    oce_cfg, oce, _, _ = load_oce_run(slot_card["source"]["run"])
    data = PlayData(cfg.data, rendition=oce_cfg.rendition)
    data.join(open_slots(cfg.data, cfg.slots))
    split = "val" if len(data.slots("val")) else "train"
    window = min(cfg.dynamics.window, data.episode_len)
    metrics: dict = {"task": data.task, "split": split}
    with torch.no_grad():
        windows = fixed_batches(data.dynamics_windows(batch_size, split, ROLLOUT_STEPS + 1, window), seed=2)
        metrics |= open_loop_errors(model, windows, horizons=tuple(range(1, ROLLOUT_STEPS + 1)))
        if contact_run is not None:
            objects = get_task(data.task).objects
            contact_cfg = run_config(contact_run)
            inputs, in_dim = contact_inputs(contact_cfg, slot_card)
            _, head = load_run(contact_run, lambda c: build_contact_head(c, in_dim, len(objects)), "contact")
            metrics |= contact_aurocs(head, inputs, fixed_batches(data.frames(256, split), seed=2), objects)
        shown = windows[0][:4]
        latents, gaps = window_moves(model, shown)
        predicted = model.dynamics.rollout(shown[SLOTS][:, :1], latents, gaps)  # (4, T, N, d)
        mask_logits, _ = oce.decoder(predicted.flatten(0, 1))
    grid = int(mask_logits.shape[-1] ** 0.5)
    labels = mask_logits.argmax(1).reshape(*predicted.shape[:2], grid, grid).numpy().astype("uint8")
    pixels = shown[keys.PIXELS][:, 1:].numpy()
    rollout_sheet(pixels, labels, scale=max(1, 128 // pixels.shape[-1])).save(out_dir / "rollout.png")
    return metrics
