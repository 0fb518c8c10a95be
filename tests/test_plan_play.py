"""Play data from a world model's own plans (``oracle=planner``): episodes start at frames of the world
model's play, play the real chunks behind each plan, resume only with the same world model and planner,
and every wrong combination is refused before anything is written."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from tests.conftest import run_script
from worlddp.data.collect import CollectionConfig, collect
from worlddp.data.dataset import PlayData
from worlddp.data.entity_states import encode_entity_states, frame_features, task_layout
from worlddp.data.play_starts import PlayFrameStarts
from worlddp.data.storage import DatasetMismatch
from worlddp.envs import keys
from worlddp.eval.phantoms import phantom, plan_first_moves
from worlddp.pipeline.dry_run import composed
from worlddp.planning import PlannerConfig, planning_start, select_targets
from worlddp.planning.latent_env import HISTORY
from worlddp.runs.loaders import load_planner_play_policy, load_world_model, planner_play_factory
from worlddp.train.world_model_stage import train_dynamics

TINY_DYNAMICS = [
    "batch_size=4",
    "train.steps=2",
    "train.eval_every=2",
    "dynamics.window=12",
    "dynamics.depth=1",
    "dynamics.hidden=16",
    "action_encoder.hidden=16",
    "action_encoder.depth=1",
    "action_encoder.heads=2",
]
GAP, HORIZON, EPISODE_LEN, GOAL_OFFSET = 4, 2, 16, 6
TINY_PLANNER = dict(
    name="pf", planning_horizon=HORIZON, num_candidates=8, top_k=2, optim_steps=1, gap=GAP, real_latents=True
)


@pytest.fixture(scope="module")
def world_model(tmp_path_factory):
    """(a 3 x 24 cube-single play dataset with its entity cache, a tiny world model trained on it)."""
    root = tmp_path_factory.mktemp("plan-play")
    collect(root / "data", CollectionConfig("cube-single", episodes=3, episode_len=24), progress=False)
    name = encode_entity_states(root / "data", progress=False).name
    cfg = composed("train", ["stage=dynamics", f"data={root / 'data'}", f"slots={name}", *TINY_DYNAMICS])
    torch.manual_seed(cfg.train.seed)
    train_dynamics(cfg, root / "dynamics")
    return root / "data", root / "dynamics"


def planner_config(data, dynamics, **planner) -> CollectionConfig:
    settings = dataclasses.asdict(PlannerConfig(**(TINY_PLANNER | planner)))
    return CollectionConfig(
        "cube-single",
        episodes=2,
        episode_len=EPISODE_LEN,
        oracle="planner",
        starts_from=str(data),
        goal_offset=GOAL_OFFSET,
        planner_from={"dynamics_run": str(dynamics), "contact_run": None, "planner": settings},
    )


def test_planner_play_starts_at_play_frames_and_plays_the_real_chunks_behind_each_plan(world_model, tmp_path):
    data, dynamics = world_model
    config = planner_config(data, dynamics)
    collect(tmp_path / "plans", config, progress=False, policy_factory=planner_play_factory(config))
    plans, starts = PlayData(tmp_path / "plans"), PlayFrameStarts(data, "cube-single", 0, GOAL_OFFSET)
    library = load_world_model(dynamics).play_chunks(GAP)  # (K, GAP, 5)
    policy = planner_play_factory(config)()
    layout = task_layout("cube-single")
    for slot, episode in enumerate(plans.episode_ids):
        first, source = plans.storage[slot * EPISODE_LEN], starts.data.storage[starts.row(episode)]
        assert torch.allclose(first[keys.QPOS], source[keys.QPOS], atol=1e-5), "the episode starts at the play frame"
        # play stores the kinematics of the substep before its qpos: the tokens agree to a millimetre
        assert torch.allclose(frame_features(layout, first, False), frame_features(layout, source, False), atol=1e-2)
        actions = plans.episode_actions(slot)  # (EPISODE_LEN, 5)
        for chunk in actions.reshape(-1, GAP, 5):
            assert (library == chunk).all(-1).all(-1).any(), "every chunk played is a real play chunk"
        assert torch.equal(policy.plan(first, episode, 0), actions[: HORIZON * GAP]), "the same plan in any worker"


def test_a_planner_play_dataset_refuses_another_planner_and_nothing_is_written(world_model, tmp_path):
    data, dynamics = world_model
    config = planner_config(data, dynamics)
    collect(
        tmp_path / "plans",
        CollectionConfig(**dataclasses.asdict(config) | {"episodes": 1}),
        progress=False,
        policy_factory=planner_play_factory(config),
    )
    other = planner_config(data, dynamics, optim_steps=2)
    with pytest.raises(DatasetMismatch, match="planner_from"):
        collect(tmp_path / "plans", other, progress=False, policy_factory=planner_play_factory(other))
    assert len(PlayData(tmp_path / "plans").episode_ids) == 1, "the episode already written is kept"
    with pytest.raises(ValueError, match="needs one"):
        collect(tmp_path / "none", config, progress=False)
    assert not (tmp_path / "none").exists()
    with pytest.raises(ValueError, match="only oracle=planner takes a policy_factory"):
        collect(tmp_path / "none", CollectionConfig("cube-single", episodes=1), policy_factory=lambda: None)
    assert not (tmp_path / "none").exists()


def test_planner_play_refuses_plans_that_are_not_real_chunks_and_starts_it_cannot_draw(world_model):
    data, dynamics = world_model
    fields = dataclasses.asdict(planner_config(data, dynamics))
    with pytest.raises(ValueError, match="needs dynamics_run"):
        CollectionConfig(**fields | {"planner_from": None})
    with pytest.raises(ValueError, match="pass starts_from"):
        CollectionConfig(**fields | {"starts_from": None})
    with pytest.raises(ValueError, match="only it takes one"):
        CollectionConfig(**fields | {"oracle": "plan"})
    settings = dataclasses.asdict(PlannerConfig(**TINY_PLANNER | {"real_latents": False}))
    with pytest.raises(ValueError, match="needs planner.real_latents=true"):
        load_planner_play_policy("cube-single", 0, str(data), GOAL_OFFSET, str(dynamics), None, settings)
    with pytest.raises(ValueError, match="models cube-single, not cube-triple"):
        load_planner_play_policy("cube-triple", 0, str(data), GOAL_OFFSET, str(dynamics), None, settings)
    with pytest.raises(ValueError, match=r"goal_offset=24 must be in 1\.\.23"):
        PlayFrameStarts(data, "cube-single", 0, 24)
    with pytest.raises(ValueError, match="holds cube-single play, not cube-triple"):
        PlayFrameStarts(data, "cube-triple", 0, GOAL_OFFSET)


def test_the_collect_recipe_builds_the_planner_from_its_overrides(world_model, tmp_path):
    data, dynamics = world_model
    planner = [f"planner.{k}={v}" for k, v in TINY_PLANNER.items() if k != "name"]
    result = run_script(
        "recipes/collect.py",
        "task=cube-single",
        "episodes=1",
        f"episode_len={EPISODE_LEN}",
        "oracle=planner",
        f"starts_from={data}",
        f"goal_offset={GOAL_OFFSET}",
        f"dynamics_run={dynamics}",
        *planner,
        f"out={tmp_path / 'plans'}",
        f"hydra.run.dir={tmp_path / 'hydra'}",
    )
    assert result.returncode == 0, result.stderr[-3000:]
    card = PlayData(tmp_path / "plans").card["collection"]
    assert card["planner_from"]["planner"]["optim_steps"] == 1 and card["planner_from"]["planner"]["real_latents"]
    assert card["planner_from"]["dynamics_run"] == str(dynamics.resolve()) and card["starts_from"] == str(
        data.resolve()
    )


def test_plan_first_moves_set_each_plans_imagined_cube_move_beside_the_recorded_one(world_model, tmp_path):
    data, dynamics = world_model
    config = planner_config(data, dynamics)
    collect(tmp_path / "plans", config, progress=False, policy_factory=planner_play_factory(config))
    plans, wm = PlayData(tmp_path / "plans"), load_world_model(dynamics)
    moves = plan_first_moves(plans, wm)
    span = GAP * HORIZON
    per_episode = (EPISODE_LEN - GAP) // span + 1
    assert moves.plan.tolist() == list(range(per_episode)) * len(plans.episode_ids)
    first = moves.slot * EPISODE_LEN + moves.plan * span  # the rows the plans were made at
    cube = plans.storage[first][keys.CUBE_POS], plans.storage[first + GAP][keys.CUBE_POS]  # (P, 1, 3) each
    assert torch.allclose(moves.real, (cube[1] - cube[0]).norm(dim=-1)[:, 0], atol=1e-5)
    assert torch.equal(moves.start_contact, plans.storage[first][keys.CONTACT].any(-1))
    # the imagination is the planner's: one step of its latent env along the played chunk's latent
    layout = task_layout("cube-single")
    before = frame_features(layout, plans.storage[first], False)  # (P, E, 9)
    tokens = wm.state_encoder(before)  # (P, N, d)
    chunks = torch.stack(
        [plans.episode_actions(int(s))[p * span : p * span + GAP] for s, p in zip(moves.slot, moves.plan)]
    )
    env = wm.latent_env(PlannerConfig(**TINY_PLANNER))
    start = planning_start(tokens[:, None], tokens, *select_targets(tokens, tokens, "all", 1))
    start.set("action", wm.model.encoder(chunks.float(), torch.full((len(chunks),), GAP)))
    after = env.step(start)["next", HISTORY][:, -1] * wm.state_encoder.scale + wm.state_encoder.mean
    imagined = (after[:, 2, :3] - before[:, 2, :3]).norm(dim=-1)  # cube-single's cube is entity 2
    assert torch.allclose(moves.imagined, imagined, atol=1e-5)
    assert phantom(torch.tensor([0.06, 0.06, 0.04]), torch.tensor([0.005, 0.02, 0.0])).tolist() == [True, False, False]
    with pytest.raises(ValueError, match="not a world model's plans: collect one with"):
        plan_first_moves(PlayData(data), wm)
