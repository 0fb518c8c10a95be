"""``TrainedWorldModel``: a trained world model (action encoder + CDiT), its state encoder and, optionally,
a contact head, with what the planners need of it (``worlddp.runs.loaders.load_world_model`` makes one):
WorldDP's slot model, a patch-state model (DINO-WM, w/o OCE) or a LeWM run, and optionally more CDiTs trained
on the same latent actions (an ensemble)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import torch
import torch.nn as nn

from worlddp.data.dataset import PlayData
from worlddp.data.slots import open_slots
from worlddp.envs import get_task
from worlddp.modules.dynamics import ContactHead
from worlddp.modules.oce import SLOTS
from worlddp.modules.world_model import WorldModel
from worlddp.planning.config import (
    PlannerConfig,
    check_time_scale,
    make_latent_env,
    make_seeds,
)
from worlddp.planning.latent_env import LatentEnv
from worlddp.planning.prior import PRIOR_CHUNKS, LatentPrior
from worlddp.planning.seeds import KeypointSeeds, PlaySeeds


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
    members: list = field(default_factory=list)  # CDiTs of an ensemble on .model's latent actions (the planner's
    #                                              cost is then the least favourable member's)
    _priors: dict = field(default_factory=dict, repr=False)  # gap -> LatentPrior, made once

    def check_time_scale(self, planner: PlannerConfig) -> None:
        """Refuse a planner whose moves lie outside this model's training windows."""
        if self.moves:
            check_time_scale(planner, **self.moves, where=f"the world model trained on {self.data}")

    def play_chunks(
        self, length: int, count: int = PRIOR_CHUNKS, starts: bool = False
    ) -> torch.Tensor | tuple[torch.Tensor, torch.Tensor]:
        """Real action chunks (count, length, 5) of its play data; with ``starts``, (chunks, the states
        (count, N, d) of its state cache at each chunk's first frame)."""
        data = PlayData(self.data)
        chunks = data.action_chunks(count, length, seed=PRIOR_SEED)
        if not starts:
            return chunks
        if self.slots is None:
            raise ValueError(f"{self.data}: a LeWM run has no state cache to find nearby play seeds in; use seeds=play")
        data.join(open_slots(self.data, self.slots))
        first = data.chunk_rows(count, length, seed=PRIOR_SEED)[:, 0]
        return chunks, data.gather(first)[SLOTS].float()

    def latent_prior(self, gap: int) -> LatentPrior:
        """Where its action encoder's latents of real play chunks of ``gap`` steps live (made once per gap)."""
        if gap not in self._priors:
            encoder = self.model.encoder
            device = next(encoder.parameters()).device
            self._priors[gap] = LatentPrior.from_chunks(encoder, self.play_chunks(gap).to(device))
        return self._priors[gap]

    def latent_env(
        self, planner: PlannerConfig, raw_actions: bool = False, move_penalty: nn.Module | None = None
    ) -> LatentEnv:
        """The latent env a planner of ``planner``'s settings searches (refused outside the training windows;
        latent actions inside the prior of real chunks when ``planner.prior``; raw chunks with ``raw_actions``;
        each move also paying ``move_penalty``, when given)."""
        self.check_time_scale(planner)
        prior = self.latent_prior(planner.gap) if planner.prior and not raw_actions else None
        return make_latent_env(
            planner,
            self.model.dynamics,
            len(get_task(self.task).objects),
            self.contact_head,
            self.contact_input,
            raw_actions=self.model.encoder if raw_actions else None,
            object_tokens=self.object_tokens,
            prior=prior,
            members=self.members,
            move_penalty=move_penalty,
        )

    def seeds(self, planner: PlannerConfig) -> KeypointSeeds | PlaySeeds | None:
        """The particle filter's seeds, from its own play data."""
        return make_seeds(planner, self.model.encoder, self.play_chunks)


PRIOR_SEED = 0  # the play chunks a prior is made from
