"""Loading the trained world model (action encoder + CDiT) and contact head that planning runs on."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from worlddp.data.slots import SLOT_CARD, SLOT_DIR
from worlddp.data.storage import load_card, read_json
from worlddp.envs import get_task
from worlddp.modules.dynamics import ContactHead
from worlddp.train.trainer import load_run, run_config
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
    slots: str  # the slot cache name (DIR/slots/NAME)
    slot_card: dict
    model: WorldModel
    contact_head: ContactHead | None = None
    contact_input: Callable | None = None


def load_world_model(dynamics_run: str | Path, contact_run: str | Path | None = None) -> TrainedWorldModel:
    """A ``stage=dynamics`` run and, optionally, a ``stage=contact`` run on the same slot cache."""
    dyn_cfg = run_config(dynamics_run)
    slot_card = read_json(Path(dyn_cfg.data) / SLOT_DIR / dyn_cfg.slots / SLOT_CARD)
    _, model = load_run(dynamics_run, lambda c: build_world_model(c, slot_card), "dynamics")
    task = load_card(dyn_cfg.data)["task"]
    out = TrainedWorldModel(task, Path(dyn_cfg.data), dyn_cfg.slots, slot_card, model.requires_grad_(False))
    if contact_run is not None:
        contact_cfg = run_config(contact_run)
        if (contact_cfg.data, contact_cfg.slots) != (dyn_cfg.data, dyn_cfg.slots):
            raise ValueError(
                f"contact run {contact_run} was trained on {contact_cfg.data} slots {contact_cfg.slots}, the dynamics run on "
                f"{dyn_cfg.data} slots {dyn_cfg.slots}: train both on the same slot cache"
            )
        out.contact_input, in_dim = contact_inputs(contact_cfg, slot_card)
        num_objects = len(get_task(task).objects)
        _, head = load_run(contact_run, lambda c: build_contact_head(c, in_dim, num_objects), "contact")
        out.contact_head = head.requires_grad_(False)
    return out
