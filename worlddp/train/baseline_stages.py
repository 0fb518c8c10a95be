"""Training stages of the baselines that do not reuse WorldDP's own stages.

* ``stage=lewm``: LeWM's pixel encoder, action encoder and one-token CDiT, jointly, with SIGReg, on
  windows of ``lewm.history + 1`` rendered frames ``lewm.stride`` steps apart.
* ``stage=subgoals``: HECRL*'s subgoal generator, a diffusion model over the N slots of a frame,
  conditioned on the current slots, the goal slots and the end effector (the DP's context). The goal
  is 1..``subgoals.goal_horizon`` steps ahead, the subgoal the frame ``subgoals.spacing`` steps ahead
  (or the goal, if nearer): the subgoal the DP can reach in one chunk.

(DINO-WM and WorldDP "w/o OCE" train with ``stage=dynamics|contact|policy`` on a patch-state cache.)
"""

from __future__ import annotations

from pathlib import Path

import torch
import torch.nn.functional as F
from omegaconf import DictConfig, OmegaConf

from worlddp.data import keys as dk
from worlddp.data.dataset import PlayData
from worlddp.data.windows import VAL_BATCHES, fixed_batches, window_moves
from worlddp.envs import keys
from worlddp.eval.world_model import open_loop_errors
from worlddp.modules.diffusion import DiffusionPolicy
from worlddp.modules.lewm import LeWorldModel, sigreg
from worlddp.modules.oce import SLOTS
from worlddp.runs.builders import build_lewm, build_subgoal_model
from worlddp.train.policy_stage import NORMALIZER_BATCHES, pair_context
from worlddp.train.trainer import TrainConfig, Trainer, make_logger, model_device
from worlddp.train.world_model_stage import finish_run, open_slot_data

SUBGOAL = "subgoal"  # the sampled pair's subgoal slots (N, d)


def _with_embeddings(model: LeWorldModel, window):
    """The window with its frames' embeddings as ``slots``, for the open-loop error of the world model."""
    out = window.to(model_device(model)).clone(False)  # not in place: the validation windows stay as they are
    out.set(SLOTS, model.embed(out[keys.PIXELS]))
    return out


def train_lewm(cfg: DictConfig, out_dir: Path) -> dict:
    data = PlayData(cfg.data, rendition=cfg.rendition)
    model = build_lewm(cfg)
    size = data.rendition[keys.PIXELS].shape[-1]
    if size != model.cfg.image_size:
        raise ValueError(
            f"rendition {cfg.rendition} is {size} px but lewm.image_size={model.cfg.image_size}: make them agree"
        )
    train_cfg = TrainConfig(**OmegaConf.to_container(cfg.train))
    generator = torch.Generator().manual_seed(train_cfg.seed)
    n_frames, stride = model.cfg.history + 1, model.cfg.stride

    def windows(split: str):
        return data.dynamics_windows(
            cfg.batch_size, split=split, n_frames=n_frames, window=stride * model.cfg.history + 1, stride=stride
        )

    buffer = windows("train")
    buffer.set_rng(generator)
    val = fixed_batches(windows(data.held_out_split), seed=1)

    def loss_fn(model, window):
        latents, gaps = window_moves(model, window)
        return model.loss(window[keys.PIXELS], latents, gaps)

    def evaluate(step: int) -> dict:
        embedded = [_with_embeddings(model, w) for w in val]
        flat = torch.cat([w[SLOTS][:, 0, 0] for w in embedded])  # (V, D) first frames
        gaussian = sigreg(torch.randn_like(flat), 256, model.cfg.sigreg_knots)
        return open_loop_errors(model, embedded, horizons=(1, model.cfg.history)) | {
            "sigreg": float(sigreg(flat, 256, model.cfg.sigreg_knots)),
            "sigreg_gaussian": float(gaussian),
            "embedding_std": float(flat.std(0).mean()),
        }

    logger = make_logger(cfg.logger.backend, out_dir, "lewm", cfg.logger.mode)
    trainer = Trainer(model, loss_fn, buffer.sample, generator, train_cfg, out_dir, logger, evaluate)
    return finish_run(
        trainer,
        cfg,
        out_dir,
        "lewm",
        {"task": data.task, "rendition": cfg.rendition, "val_windows": VAL_BATCHES * cfg.batch_size},
    )


class SubgoalTriples:
    """Samples (current, goal) pairs and adds the subgoal slots ``spacing`` steps after the current frame
    (the goal's, if it is nearer)."""

    def __init__(self, data: PlayData, batch_size: int, split: str, spacing: int, goal_horizon: int):
        self.data, self.spacing = data, spacing
        self.buffer = data.policy_pairs(batch_size, split=split, horizon=goal_horizon)

    def set_rng(self, generator: torch.Generator) -> None:
        self.buffer.set_rng(generator)

    def sample(self):
        pairs = self.buffer.sample()
        rows = pairs[dk.ROW].squeeze(-1) + pairs[dk.GOAL_OFFSET].clamp(max=self.spacing)
        pairs.set(SUBGOAL, self.data.gather(rows)[SLOTS])
        return pairs


def subgoal_errors(model: DiffusionPolicy, triples: list, seed: int = 0) -> dict:
    """MSE of sampled subgoals to the true ones, and its ratio to copying the current slots."""
    generator = torch.Generator().manual_seed(seed)
    sampled = copy = 0.0
    for batch in triples:
        batch = batch.to(model_device(model))
        truth = batch[SUBGOAL]
        sampled += F.mse_loss(model.sample(pair_context(batch), generator=generator), truth).item()
        copy += F.mse_loss(batch[SLOTS], truth).item()
    return {"subgoal_mse": sampled / len(triples), "copy_mse": copy / len(triples), "ratio_to_copy": sampled / copy}


def train_subgoals(cfg: DictConfig, out_dir: Path) -> dict:
    data, slot_card = open_slot_data(cfg)
    model = build_subgoal_model(cfg, slot_card)
    s = cfg.subgoals
    train_cfg = TrainConfig(**OmegaConf.to_container(cfg.train))
    generator = torch.Generator().manual_seed(train_cfg.seed)
    triples = SubgoalTriples(data, cfg.batch_size, "train", s.spacing, s.goal_horizon)
    triples.set_rng(torch.Generator().manual_seed(train_cfg.seed + 1000))
    fitting = [triples.sample() for _ in range(NORMALIZER_BATCHES)]
    model.normalizer.fit(torch.cat([b[SUBGOAL] for b in fitting]), torch.cat([pair_context(b) for b in fitting]))
    triples.set_rng(generator)
    val_triples = SubgoalTriples(data, cfg.batch_size, data.held_out_split, s.spacing, s.goal_horizon)
    val_triples.set_rng(torch.Generator().manual_seed(1))
    val = [val_triples.sample() for _ in range(VAL_BATCHES)]

    def loss_fn(model, batch):
        return {"loss": model.loss(pair_context(batch), batch[SUBGOAL])}

    def evaluate(step: int) -> dict:
        return subgoal_errors(model, val)

    logger = make_logger(cfg.logger.backend, out_dir, "subgoals", cfg.logger.mode)
    trainer = Trainer(
        model,
        loss_fn,
        triples.sample,
        generator,
        train_cfg,
        out_dir,
        logger,
        evaluate,
        after_step=DiffusionPolicy.update_ema,
    )
    extra = {"task": data.task, "slots": cfg.slots, "spacing": s.spacing, "val_triples": VAL_BATCHES * cfg.batch_size}
    return finish_run(trainer, cfg, out_dir, "subgoals", extra)
