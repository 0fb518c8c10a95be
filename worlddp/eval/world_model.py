"""Evaluation of a trained world model: open-loop slot error against copying, at the training windows'
random gaps and at the planner's own moves (T moves of ``gap`` steps, all slots and object slots alone),
contact AUROC, and a picture of ground-truth frames beside the masks the OCE decoder reads from the
predicted slots and, given a pixel decoder run, its images of them (entity states: an object's track,
true and predicted)."""

from __future__ import annotations

from pathlib import Path

import torch
import torch.nn as nn
import torch.nn.functional as F

from worlddp.data.dataset import PlayData
from worlddp.data.entity_states import is_entity_cache, open_tokens_like
from worlddp.data.slots import open_slots, run_slot_card
from worlddp.data.windows import fixed_batches, window_moves
from worlddp.envs import get_task, keys
from worlddp.figures import line_chart, rollout_sheet
from worlddp.modules.oce import SLOTS
from worlddp.planning.cost import FIRST_OBJECT_SLOT
from worlddp.runs.builders import build_contact_head, build_world_model
from worlddp.runs.loaders import contact_inputs, load_oce_run, load_pixel_decoder
from worlddp.runs.reading import load_run, run_config

ROLLOUT_STEPS = 4
PLANNER_HISTORY = 1  # frames the hierarchical policy's latent env keeps (worlddp.policy.hierarchical)


def planner_move_errors(model, data: PlayData, split: str, gap: int, moves: int, batch_size: int) -> dict:
    """Open-loop error / copying after 1..``moves`` moves of ``gap`` steps (windows every ``gap`` steps), each
    predicted from the last frame alone as the planner's latent env does, over all slots
    (``planner_ratio_k``) and over the object slots alone (``planner_object_ratio_k``)."""
    if gap * moves >= data.episode_len:
        raise ValueError(
            f"planner moves {moves} x gap {gap} = {gap * moves} steps do not fit episodes of {data.episode_len} steps: "
            "pass planner_gap and planner_horizon that do"
        )
    windows = fixed_batches(data.dynamics_windows(batch_size, split, moves + 1, stride=gap), seed=3)
    horizons = tuple(range(1, moves + 1))
    every = open_loop_errors(model, windows, horizons, context=PLANNER_HISTORY)
    objects = open_loop_errors(model, windows, horizons, slots=slice(FIRST_OBJECT_SLOT, None), context=PLANNER_HISTORY)
    return (
        {f"planner_ratio_{h}": every[f"error_ratio_{h}"] for h in horizons}
        | {f"planner_object_ratio_{h}": objects[f"error_ratio_{h}"] for h in horizons}
        | {"planner_gap": gap, "planner_moves": moves}
    )


def evaluate_world_model(
    dynamics_run: str | Path,
    contact_run: str | Path | None,
    out_dir: Path,
    batch_size: int = 64,
    planner_gap: int | None = None,
    planner_horizon: int | None = None,
    decoder_run: str | Path | None = None,
    data_dir: str | Path | None = None,
) -> dict:
    """The world model's (and contact head's) figures on the held-out episodes of its own play data, or of
    ``data_dir``, another dataset whose entity tokens are encoded like its own (e.g. action replay)."""
    dynamics_run = Path(dynamics_run)
    cfg = run_config(dynamics_run)
    slot_card = run_slot_card(cfg)
    _, model = load_run(dynamics_run, lambda c: build_world_model(c, slot_card), "dynamics")
    oce_cfg, oce = (None, None) if is_entity_cache(slot_card) else load_oce_run(slot_card["source"]["run"])[:2]
    if data_dir is not None:
        data = open_tokens_like(data_dir, cfg.data, cfg.slots, slot_card, "data")
    else:
        data = PlayData(cfg.data, rendition=None if oce_cfg is None else oce_cfg.rendition)
        data.join(open_slots(cfg.data, cfg.slots))
    split = data.held_out_split
    window = min(cfg.dynamics.window, data.episode_len)
    metrics: dict = {"task": data.task, "split": split, "data": str(data.root)}
    with torch.no_grad():
        windows = fixed_batches(data.dynamics_windows(batch_size, split, ROLLOUT_STEPS + 1, window), seed=2)
        metrics |= open_loop_errors(model, windows, horizons=tuple(range(1, ROLLOUT_STEPS + 1)))
        if planner_gap is not None:
            metrics |= planner_move_errors(model, data, split, planner_gap, planner_horizon, batch_size)
        if contact_run is not None:
            objects = get_task(data.task).objects
            contact_cfg = run_config(contact_run)
            inputs, in_dim = contact_inputs(contact_cfg, slot_card)
            _, head = load_run(contact_run, lambda c: build_contact_head(c, in_dim, len(objects)), "contact")
            metrics |= contact_aurocs(head, inputs, fixed_batches(data.frames(256, split), seed=2), objects)
        shown = windows[0][:4]
        latents, gaps = window_moves(model, shown)
        predicted = model.dynamics.rollout(shown[SLOTS][:, :1], latents, gaps)  # (4, T, N, d)
    if oce is None:
        object_track_chart(shown, predicted, gaps).save(out_dir / "rollout.png")
        return metrics
    labels = oce.entity_map(predicted)  # (4, T, g, g)
    pixels = shown[keys.PIXELS][:, 1:].numpy()
    decoded = (
        None if decoder_run is None else load_pixel_decoder(decoder_run).images(predicted).numpy()
    )  # (4, T, 3, H, W)
    rollout_sheet(pixels, labels, scale=max(1, 128 // pixels.shape[-1]), decoded=decoded).save(out_dir / "rollout.png")
    return metrics


def object_track_chart(shown, predicted: torch.Tensor, gaps: torch.Tensor):
    """Entity states: the first object token's first column (a cube's normalised x) over each shown window,
    ground truth beside the open-loop prediction, against the window's env steps."""
    steps = gaps.cumsum(-1)  # (W, T)
    series = {}
    for w in range(min(2, len(predicted))):
        xs = [0.0, *steps[w].tolist()]
        series[f"window {w} truth"] = (xs, shown[SLOTS][w, :, FIRST_OBJECT_SLOT, 0].tolist())
        series[f"window {w} predicted"] = (
            xs,
            [float(shown[SLOTS][w, 0, FIRST_OBJECT_SLOT, 0]), *predicted[w, :, FIRST_OBJECT_SLOT, 0].tolist()],
        )
    return line_chart("world model rollout: first object token, column 0 (normalised x), truth vs open loop", series)


def open_loop_errors(
    model: nn.Module,
    windows: list,
    horizons: tuple[int, ...] = (1, 3),
    slots: slice = slice(None),
    context: int | None = None,
) -> dict:
    """Open-loop MSE of slots rolled out from each window's first frame, and its ratio to the error of
    copying that frame (``error_ratio_h`` < 1: better than standing still), summed over ``windows``;
    ``slots`` selects the slots scored (default: all), ``context`` the frames each prediction sees."""
    model_err, copy_err = dict.fromkeys(horizons, 0.0), dict.fromkeys(horizons, 0.0)
    for window in windows:
        window = window.to(next(model.parameters()).device)
        frames = window[SLOTS]
        latents, gaps = window_moves(model, window)
        rolled = model.dynamics.rollout(frames[:, :1], latents[:, : max(horizons)], gaps[:, : max(horizons)], context)[
            :, :, slots
        ]
        truth = frames[:, :, slots]
        for h in horizons:
            model_err[h] += F.mse_loss(rolled[:, h - 1], truth[:, h]).item()
            copy_err[h] += F.mse_loss(truth[:, 0], truth[:, h]).item()
    return {f"error_ratio_{h}": model_err[h] / copy_err[h] for h in horizons} | {
        f"mse_{h}": model_err[h] / len(windows) for h in horizons
    }


def auroc(scores: torch.Tensor, labels: torch.Tensor) -> float:
    """Area under the ROC curve (probability that a positive outranks a negative); nan without both."""
    labels = labels.bool()
    pos, neg = scores[labels], scores[~labels]
    if len(pos) == 0 or len(neg) == 0:
        return float("nan")
    ranks = torch.cat([pos, neg]).argsort().argsort().float() + 1  # ties are rare for float logits
    return float((ranks[: len(pos)].sum() - len(pos) * (len(pos) + 1) / 2) / (len(pos) * len(neg)))


def contact_aurocs(head: nn.Module, inputs, frames: list, objects: tuple[str, ...]) -> dict:
    device = next(head.parameters()).device
    logits = torch.cat([head(inputs(f[SLOTS].to(device))).cpu() for f in frames])
    labels = torch.cat([f[keys.CONTACT] for f in frames])
    return {f"auroc_{name}": auroc(logits[:, i], labels[:, i]) for i, name in enumerate(objects)}
