"""Loading trained models back: each loader reads a run (``worlddp.runs.reading``), rebuilds its model with
the builder training used (``worlddp.runs.builders``) and returns it frozen, in eval mode, with what it
needs at run time: the state encoder of its state cache and the rendition the envs must render."""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from functools import partial
from pathlib import Path

import torch
import torch.nn as nn
from omegaconf import DictConfig

from worlddp.data.dataset import PlayData
from worlddp.data.entity_states import is_entity_cache, task_layout
from worlddp.data.patch_states import is_patch_cache
from worlddp.data.play_starts import PlayFrameStarts
from worlddp.data.slots import run_slot_card
from worlddp.data.storage import RENDITION_CARD, RENDITIONS, load_card, read_json
from worlddp.envs import get_task
from worlddp.modules.backbones import make_backbone
from worlddp.modules.pixel_decoder import PixelDecoder
from worlddp.modules.state_encoders import (
    EntityStateEncoder,
    LeWMEncoder,
    PatchEncoder,
    SlotEncoder,
)
from worlddp.modules.world_model import ReconstructionMean, flatten_slots
from worlddp.planning import PlannerConfig, make_planner
from worlddp.planning.models import TrainedWorldModel
from worlddp.policy.plan_play import PlannerPlayPolicy
from worlddp.policy.trained import TrainedPolicy
from worlddp.runs.builders import (
    build_contact_head,
    build_lewm,
    build_oce,
    build_pixel_decoder,
    build_policy,
    build_world_model,
)
from worlddp.runs.reading import CHECKPOINT, load_run, run_config, same_path


def load_oce_run(run: str | Path):
    """(config, OCE with the run's last checkpoint, backbone, checkpoint checksum) of a ``stage=oce`` run."""
    built = {}

    def build(cfg):
        data = PlayData(cfg.data, rendition=cfg.rendition)
        built["backbone"] = backbone = make_backbone(cfg.backbone.name, cfg.backbone.patch_size, cfg.backbone.weights)
        grid = data.rendition["pixels"].shape[-1] // backbone.patch_size
        return build_oce(cfg, get_task(data.task).entities, backbone.feature_dim, grid * grid)

    cfg, model = load_run(run, build, "oce")
    checksum = hashlib.sha256((Path(run) / CHECKPOINT).read_bytes()).hexdigest()[:16]
    return cfg, model, built["backbone"], checksum


def load_slot_encoder(oce_run: str | Path) -> SlotEncoder:
    """The backbone and OCE of a ``stage=oce`` run, frozen, in eval mode."""
    _, oce, backbone, _ = load_oce_run(oce_run)
    return SlotEncoder(backbone.module, oce).eval()


def load_state_encoder(data: str | Path, slot_card: dict) -> tuple[nn.Module, int | None, str | None]:
    """(observations -> the states of a cache, its rendition's image size, its look) for a slot, patch or
    entity cache of the dataset ``data``: evaluation envs must render what the states were made from
    (entity tokens: nothing, size and look None)."""
    if is_entity_cache(slot_card):
        return load_entity_encoder(slot_card["source"]), None, None
    if is_patch_cache(slot_card):
        encoder, rendition = (
            load_patch_encoder(slot_card["source"], slot_card["num_slots"]),
            slot_card["source"]["rendition"],
        )
    else:
        oce_run = slot_card["source"]["run"]
        encoder, rendition, data = load_slot_encoder(oce_run), run_config(oce_run).rendition, run_config(oce_run).data
    source = read_json(Path(data) / RENDITIONS / rendition / RENDITION_CARD)["source"]
    return encoder, source["image_size"], source["look"]


def cache_rendition(slot_card: dict) -> str:
    """The rendition a slot or patch cache's states were made from (entity caches have none)."""
    if is_entity_cache(slot_card):
        raise ValueError(
            "entity-state caches are made from the simulator state, not from images: they have no rendition"
        )
    if is_patch_cache(slot_card):
        return slot_card["source"]["rendition"]
    return run_config(slot_card["source"]["run"]).rendition


def load_pixel_decoder(run: str | Path) -> PixelDecoder:
    """A ``stage=pixel_decoder`` run's decoder, frozen, in eval mode."""
    cfg = run_config(run, "pixel_decoder")
    slot_card = run_slot_card(cfg)
    image_size = read_json(Path(cfg.data) / RENDITIONS / cache_rendition(slot_card) / RENDITION_CARD)["source"][
        "image_size"
    ]
    _, decoder = load_run(run, lambda c: build_pixel_decoder(c, slot_card, image_size), "pixel_decoder")
    return decoder.requires_grad_(False)


def load_patch_encoder(source: dict, num_tokens: int) -> PatchEncoder:
    """The backbone and pooling a patch-state cache was made with (its weights checked by checksum)."""
    backbone = make_backbone(source["backbone"], source["patch_size"], source["weights"])
    if backbone.checksum != source["checksum"]:
        raise ValueError(
            f"the backbone weights {source['weights']} (checksum {backbone.checksum}) are not the ones the patch "
            f"states were made with ({source['checksum']})"
        )
    return PatchEncoder(backbone.module, source["pool"], num_tokens).eval()


def load_entity_encoder(source: dict) -> EntityStateEncoder:
    """The normalisation an entity-state cache was made with."""
    return EntityStateEncoder(torch.tensor(source["mean"]), torch.tensor(source["scale"])).eval()


def dynamics_windows(cfg: DictConfig) -> dict:
    """The training windows of a ``stage=dynamics`` run's config: window, n_frames, stride."""
    return {"window": cfg.dynamics.window, "n_frames": cfg.dynamics.n_frames, "stride": cfg.dynamics.get("stride")}


def shared_action_encoder(cfg: DictConfig, source_run: str | Path) -> nn.Module:
    """The action encoder of the ``stage=dynamics`` run ``source_run``, for a dynamics run of config ``cfg``
    that trains a CDiT on its latent actions (an ensemble member): refused unless both read the same state
    cache, through the same action-encoder architecture, on the same training windows."""
    source = run_config(source_run, "dynamics")

    def shared(c: DictConfig) -> dict:
        windows = dynamics_windows(c)
        return {"data": str(Path(c.data).resolve()), "slots": c.slots, "action_encoder": dict(c.action_encoder)} | {
            f"dynamics.{k}": v for k, v in windows.items()
        }

    theirs, mine = shared(source), shared(cfg)
    differ = [f"{k} {theirs[k]} there, {mine[k]} here" for k in theirs if theirs[k] != mine[k]]
    if differ:
        raise ValueError(
            f"dynamics.action_encoder_from={source_run}: an ensemble member trains on the same data, slots, action "
            f"encoder and windows as the run whose latent actions it reads, but {'; '.join(differ)}"
        )
    slot_card = run_slot_card(source)
    _, model = load_run(source_run, lambda c: build_world_model(c, slot_card), "dynamics")
    return model.encoder


def contact_inputs(cfg: DictConfig, slot_card: dict):
    """(slots (B, N, d) -> contact-head input, its size) for ``contact.input``: flattened slots, or the
    mean over patches of the frozen OCE decoder's reconstruction from the slots (the paper's "mean of
    patch features", computable from predicted slots at planning time). Both are picklable, so policies
    that hold them can go to collector workers."""
    if cfg.contact.input == "slots":
        return flatten_slots, slot_card["num_slots"] * slot_card["slot_dim"]
    if cfg.contact.input != "reconstruction":
        raise ValueError(f"contact.input={cfg.contact.input!r} is not one of slots, reconstruction")
    _, oce, backbone, _ = load_oce_run(slot_card["source"]["run"])
    return ReconstructionMean(oce.decoder), backbone.feature_dim


def load_trained_policy(run: str | Path) -> TrainedPolicy:
    """A ``stage=policy`` run, the encoder of its state cache (OCE slots or patches) and its rendition."""
    cfg = run_config(run, "policy")
    slot_card = run_slot_card(cfg)
    _, policy = load_run(run, lambda c: build_policy(c, slot_card), "policy")
    encoder, image_size, look = load_state_encoder(cfg.data, slot_card)
    task = load_card(cfg.data)["task"]
    return TrainedPolicy(task, policy.requires_grad_(False), encoder, image_size, look)


def _load_lewm(run: str | Path, cfg) -> TrainedWorldModel:
    _, model = load_run(run, build_lewm, "lewm")
    model.requires_grad_(False)
    source = read_json(Path(cfg.data) / RENDITIONS / cfg.rendition / RENDITION_CARD)["source"]
    card = {"num_slots": 1, "slot_dim": model.cfg.embed_dim}
    task = load_card(cfg.data)["task"]
    return TrainedWorldModel(
        task, Path(cfg.data), None, card, model, LeWMEncoder(model), source["image_size"], source["look"], False
    )


def load_ensemble_members(dynamics_run: str | Path, model: nn.Module, member_runs: Sequence) -> list[nn.Module]:
    """The CDiTs of ``stage=dynamics`` runs trained on the latent actions of ``dynamics_run`` (whose world
    model is ``model``): each with ``dynamics.action_encoder_from`` that run and its action encoder unchanged."""
    members = []
    for run in member_runs:
        cfg = run_config(run, "dynamics")
        source = cfg.dynamics.get("action_encoder_from")
        if source is None or not same_path(source, dynamics_run):
            raise ValueError(
                f"ensemble run {run} was trained with dynamics.action_encoder_from={source}, not on the latent "
                f"actions of {dynamics_run}: train it with recipes/train.py stage=dynamics "
                f"dynamics.action_encoder_from={dynamics_run} (and another train.seed)"
            )
        _, member = load_run(run, lambda c: build_world_model(c, run_slot_card(c)), "dynamics")
        mine, theirs = model.encoder.state_dict(), member.encoder.state_dict()
        if any(not torch.equal(mine[k], theirs[k]) for k in mine):
            raise ValueError(
                f"ensemble run {run} holds another action encoder than {dynamics_run} (was that run trained again "
                "since?): train the member again on its final checkpoint"
            )
        members.append(member.dynamics.requires_grad_(False))
    return members


def load_world_model(
    dynamics_run: str | Path, contact_run: str | Path | None = None, ensemble_runs: Sequence = ()
) -> TrainedWorldModel:
    """A ``stage=dynamics`` run (on a slot or patch cache) or a ``stage=lewm`` run and, optionally, a
    ``stage=contact`` run on the same state cache and the ``ensemble_runs`` whose CDiTs read its latent
    actions (``load_ensemble_members``)."""
    dyn_cfg = run_config(dynamics_run, ("dynamics", "lewm"))
    if dyn_cfg.get("stage") == "lewm":
        if contact_run is not None or ensemble_runs:
            raise ValueError(
                "a LeWM world model has no contact head or ensemble: pass contact_run=null ensemble_runs=[]"
            )
        return _load_lewm(dynamics_run, dyn_cfg)
    slot_card = run_slot_card(dyn_cfg)
    _, model = load_run(dynamics_run, lambda c: build_world_model(c, slot_card), "dynamics")
    task = load_card(dyn_cfg.data)["task"]
    encoder, image_size, look = load_state_encoder(dyn_cfg.data, slot_card)
    episode_len = load_card(dyn_cfg.data)["collection"]["episode_len"]
    moves = dynamics_windows(dyn_cfg)
    moves["window"] = min(moves["window"], episode_len)
    out = TrainedWorldModel(
        task,
        Path(dyn_cfg.data),
        dyn_cfg.slots,
        slot_card,
        model.requires_grad_(False),
        encoder,
        image_size,
        look,
        not is_patch_cache(slot_card),
        moves=moves,
        members=load_ensemble_members(dynamics_run, model, ensemble_runs),
    )
    if contact_run is not None:
        contact_cfg = run_config(contact_run, "contact")
        if (same_path(contact_cfg.data, dyn_cfg.data), contact_cfg.slots) != (True, dyn_cfg.slots):
            raise ValueError(
                f"contact run {contact_run} was trained on {contact_cfg.data} slots {contact_cfg.slots}, the "
                "dynamics run on "
                f"{dyn_cfg.data} slots {dyn_cfg.slots}: train both on the same slot cache"
            )
        out.contact_input, in_dim = contact_inputs(contact_cfg, slot_card)
        num_objects = len(get_task(task).objects)
        _, head = load_run(contact_run, lambda c: build_contact_head(c, in_dim, num_objects), "contact")
        out.contact_head = head.requires_grad_(False)
    return out


def load_planner_play_policy(
    task: str,
    seed: int,
    starts_from: str,
    goal_offset: int,
    dynamics_run: str,
    contact_run: str | None,
    planner: dict,
) -> PlannerPlayPolicy:
    """The play policy of ``oracle=planner`` collection (``worlddp.policy.plan_play``): the world model of
    ``dynamics_run`` (and ``contact_run``'s head) planning with the ``PlannerConfig`` fields ``planner``
    from ``starts_from``'s train frames towards the frames ``goal_offset`` steps later."""
    wm = load_world_model(dynamics_run, contact_run)
    if wm.task != get_task(task).name:
        raise ValueError(f"dynamics_run={dynamics_run} models {wm.task}, not {task}: pass a {task} world model")
    if wm.slots is None or not is_entity_cache(wm.slot_card):
        raise ValueError(
            f"dynamics_run={dynamics_run} does not read entity tokens: oracle=planner plans from the simulator "
            "state, on the entity-state track (a world model trained on slots=entities-...)"
        )
    cfg = PlannerConfig.from_config(planner)
    starts = PlayFrameStarts(starts_from, task, seed, goal_offset)
    return PlannerPlayPolicy(
        make_planner(cfg, wm.latent_env(cfg)),
        wm.latent_prior(cfg.gap),
        wm.play_chunks(cfg.gap),
        wm.state_encoder,
        starts,
        task_layout(task),
        seeds=wm.seeds(cfg),
        num_objects=len(get_task(task).objects),
    )


def planner_play_factory(config) -> partial:
    """The picklable factory of an ``oracle=planner`` ``CollectionConfig``'s play policy (for ``collect``)."""
    planner_from = config.planner_from
    return partial(
        load_planner_play_policy,
        config.task,
        config.seed,
        config.starts_from,
        config.goal_offset,
        planner_from["dynamics_run"],
        planner_from.get("contact_run"),
        planner_from["planner"],
    )
