"""Loading a trained world model (action encoder + CDiT), its state encoder and, optionally, a contact
head: WorldDP's slot model, a patch-state model (DINO-WM, w/o OCE) or a LeWM run."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import torch
import torch.nn as nn

from worlddp.data.dataset import PlayData
from worlddp.data.slots import run_slot_card
from worlddp.data.storage import RENDITION_CARD, RENDITIONS, load_card, read_json
from worlddp.envs import get_task
from worlddp.modules.dynamics import ContactHead
from worlddp.modules.lewm import LeWMEncoder
from worlddp.planning.config import PlannerConfig, check_time_scale, make_latent_env, make_seeds
from worlddp.planning.latent_env import LatentEnv
from worlddp.planning.prior import PRIOR_CHUNKS, LatentPrior
from worlddp.planning.seeds import KeypointSeeds, PlaySeeds
from worlddp.policy.encoder import is_patch_cache, load_state_encoder
from worlddp.train.baseline_stages import build_lewm
from worlddp.train.trainer import load_run, run_config, same_path
from worlddp.train.world_model_stage import (
    WorldModel,
    build_contact_head,
    build_world_model,
    contact_inputs,
)


@dataclass
class TrainedWorldModel:
    """The parts of a trained world model, with where they came from."""

    task: str
    data: Path  # the play dataset it was trained on
    slots: str | None  # the state cache name (DIR/slots/NAME); None for LeWM (states from its own encoder)
    slot_card: dict  # num_slots and slot_dim of its states (and, for caches, their source)
    model: WorldModel  # .encoder: the action encoder, .dynamics: the CDiT
    state_encoder: nn.Module  # camera images -> its states
    image_size: int | None  # the rendition its states were made from (None: entity states, nothing rendered)
    look: str | None
    object_tokens: bool  # states are robot, background and object slots
    contact_head: ContactHead | None = None
    contact_input: Callable | None = None
    moves: dict = field(default_factory=dict)  # the training windows: window, n_frames, stride
    _priors: dict = field(default_factory=dict, repr=False)  # gap -> LatentPrior, made once

    def check_time_scale(self, planner: PlannerConfig) -> None:
        """Refuse a planner whose moves lie outside this model's training windows."""
        if self.moves:
            check_time_scale(planner, **self.moves, where=f"the world model trained on {self.data}")

    def play_chunks(self, length: int, count: int = PRIOR_CHUNKS) -> torch.Tensor:
        """Real action chunks (count, length, 5) of its play data."""
        return PlayData(self.data).action_chunks(count, length, seed=PRIOR_SEED)

    def latent_prior(self, gap: int) -> LatentPrior:
        """Where its action encoder's latents of real play chunks of ``gap`` steps live (made once per gap)."""
        if gap not in self._priors:
            encoder = self.model.encoder
            device = next(encoder.parameters()).device
            self._priors[gap] = LatentPrior.from_chunks(encoder, self.play_chunks(gap).to(device))
        return self._priors[gap]

    def latent_env(self, planner: PlannerConfig, raw_actions: bool = False) -> LatentEnv:
        """The latent env a planner of ``planner``'s settings searches (refused outside the training windows;
        latent actions inside the prior of real chunks when ``planner.prior``; raw chunks with ``raw_actions``)."""
        self.check_time_scale(planner)
        prior = self.latent_prior(planner.gap) if planner.prior and not raw_actions else None
        return make_latent_env(
            planner, self.model.dynamics, len(get_task(self.task).objects), self.contact_head, self.contact_input,
            raw_actions=self.model.encoder if raw_actions else None, object_tokens=self.object_tokens, prior=prior,
        )

    def seeds(self, planner: PlannerConfig) -> KeypointSeeds | PlaySeeds | None:
        """The particle filter's seeds, from its own play data."""
        return make_seeds(planner, self.model.encoder, lambda length, count: self.play_chunks(length, count))


PRIOR_SEED = 0  # the play chunks a prior is made from


def _load_lewm(run: str | Path, cfg) -> TrainedWorldModel:
    _, model = load_run(run, build_lewm, "lewm")
    model.requires_grad_(False)
    source = read_json(Path(cfg.data) / RENDITIONS / cfg.rendition / RENDITION_CARD)["source"]
    card = {"num_slots": 1, "slot_dim": model.cfg.embed_dim}
    task = load_card(cfg.data)["task"]
    return TrainedWorldModel(task, Path(cfg.data), None, card, model, LeWMEncoder(model), source["image_size"], source["look"], False)


def load_world_model(dynamics_run: str | Path, contact_run: str | Path | None = None) -> TrainedWorldModel:
    """A ``stage=dynamics`` run (on a slot or patch cache) or a ``stage=lewm`` run and, optionally, a
    ``stage=contact`` run on the same state cache."""
    dyn_cfg = run_config(dynamics_run, ("dynamics", "lewm"))
    if dyn_cfg.get("stage") == "lewm":
        if contact_run is not None:
            raise ValueError("a LeWM world model has no contact head: pass contact_run=null")
        return _load_lewm(dynamics_run, dyn_cfg)
    slot_card = run_slot_card(dyn_cfg)
    _, model = load_run(dynamics_run, lambda c: build_world_model(c, slot_card), "dynamics")
    task = load_card(dyn_cfg.data)["task"]
    encoder, image_size, look = load_state_encoder(dyn_cfg.data, slot_card)
    episode_len = load_card(dyn_cfg.data)["collection"]["episode_len"]
    moves = {"window": min(dyn_cfg.dynamics.window, episode_len), "n_frames": dyn_cfg.dynamics.n_frames, "stride": dyn_cfg.dynamics.get("stride")}
    out = TrainedWorldModel(
        task, Path(dyn_cfg.data), dyn_cfg.slots, slot_card, model.requires_grad_(False), encoder, image_size, look, not is_patch_cache(slot_card),
        moves=moves,
    )
    if contact_run is not None:
        contact_cfg = run_config(contact_run, "contact")
        if (same_path(contact_cfg.data, dyn_cfg.data), contact_cfg.slots) != (True, dyn_cfg.slots):
            raise ValueError(
                f"contact run {contact_run} was trained on {contact_cfg.data} slots {contact_cfg.slots}, the dynamics run on "
                f"{dyn_cfg.data} slots {dyn_cfg.slots}: train both on the same slot cache"
            )
        out.contact_input, in_dim = contact_inputs(contact_cfg, slot_card)
        num_objects = len(get_task(task).objects)
        _, head = load_run(contact_run, lambda c: build_contact_head(c, in_dim, num_objects), "contact")
        out.contact_head = head.requires_grad_(False)
    return out
