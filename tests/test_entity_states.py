"""The entity-state track: token layout and normalisation for every task, the entity-token cache (the
env and the cache agree; a cache of another dataset is refused), and the hierarchical policy on entity
states under ``env.rollout`` and a collector, nothing rendered."""

from __future__ import annotations

import math
import shutil

import numpy as np
import pytest
import torch

from worlddp.data.collect import CollectionConfig, collect
from worlddp.data.dataset import PlayData
from worlddp.data.entity_states import (
    encode_entity_states,
    normalisation,
    open_tokens_like,
    stored_features,
)
from worlddp.data.play_env import PlayEnv
from worlddp.data.play_policy import ActionReplayPolicy
from worlddp.data.slots import SLOT_CARD, open_slots, run_slot_card
from worlddp.data.storage import (
    CARD,
    DatasetMismatch,
    load_card,
    read_json,
    update_counts,
    write_json_atomic,
)
from worlddp.envs import TASKS, SimState, get_task, keys, make_env
from worlddp.envs.entities import (
    ENTITY_WIDTH,
    EntityLayout,
    entity_features,
    simulator_features,
    slide_objects,
)
from worlddp.eval.diagnostics import episode_diagnostics
from worlddp.eval.methods import grasped_first
from worlddp.modules.diffusion import DiffusionPolicy, DiffusionPolicyConfig
from worlddp.modules.dynamics import CDiT, CDiTConfig, ContactHead, ContactHeadConfig
from worlddp.modules.oce import SLOTS
from worlddp.modules.state_encoders import EntityStateEncoder
from worlddp.modules.world_model import flatten_slots
from worlddp.planning import ObjectCentricCost, ParticleFilterPlanner
from worlddp.planning.grasp_goal import GRASP_CLOSURE, REACHES, GraspGoal, grasp_mask, is_grasp_plan
from worlddp.planning.latent_env import GOAL as GOAL_SLOTS
from worlddp.planning.latent_env import LatentEnv
from worlddp.planning.slide_coupling import SlideCoupling
from worlddp.policy import ChunkExecutor
from worlddp.policy.hierarchical import (
    DEFAULT_STAGES,
    HierarchicalPolicy,
    PlannedSubgoals,
    SubgoalScheduler,
    scored_objects,
)
from worlddp.policy.keys import PLAN_LENGTH, PLAN_SECONDS, PLANNED, SUBGOAL, SUBGOAL_STEPS, TARGET
from worlddp.policy.time_scales import TimeScaledSubgoals
from worlddp.runs.loaders import load_state_encoder


@pytest.mark.parametrize("task", list(TASKS))
def test_an_unrendered_env_observes_one_token_per_entity_in_slot_order(task):
    env = make_env(task, seed=0, budget=3, render=False)
    td = env.reset()
    spec = get_task(task)
    assert keys.PIXELS not in td.keys() and keys.ENTITY_MASKS not in td.keys()
    tokens, goal = td[keys.ENTITY_STATE], td[keys.GOAL_ENTITY_STATE]
    assert tokens.shape == goal.shape == (len(spec.entities), ENTITY_WIDTH)
    assert torch.allclose(tokens[0, :3], td[keys.EE_POS]) and torch.allclose(tokens[0, 5:6], td[keys.GRIPPER_STATE])
    assert torch.allclose(tokens[0, 3:5], torch.cat([td[keys.EE_YAW].sin(), td[keys.EE_YAW].cos()]), atol=1e-6)
    assert tokens[1].abs().sum() == 0, "the background token is constant"
    cubes = [i for i, name in enumerate(spec.objects) if name.startswith("cube")]
    assert torch.allclose(tokens[[2 + i for i in cubes], :3], td[keys.CUBE_POS], atol=1e-6)
    assert torch.allclose(goal[[2 + i for i in cubes], :3], td[keys.GOAL_CUBE_POS], atol=1e-6)
    if spec.is_scene:
        assert tokens[[3, 4], 0].tolist() == td[keys.BUTTON_STATES].float().tolist()
        assert tokens[5, 0] == td[keys.DRAWER_POS][0] and tokens[6, 0] == td[keys.WINDOW_POS][0]
        assert tokens[3:, 1:].abs().sum() == 0, "buttons, drawer and window use one column, the rest is padding"
    step = env.rand_step(td)
    assert torch.equal(step["next", keys.GOAL_ENTITY_STATE], goal), "the goal's tokens stay for the episode"
    env.close()


def test_a_known_state_gives_known_tokens():
    layout = EntityLayout(get_task("scene-direct").entities, cube_qpos=(2,))
    yaw = math.radians(30)
    qpos = torch.zeros(9)
    qpos[2:5] = torch.tensor([0.4, -0.1, 0.02])
    qpos[5:9] = torch.tensor([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])  # (w, x, y, z): 30 degrees about z
    tokens = entity_features(
        layout,
        [0.1, 0.2, 0.3],
        [math.pi / 2],
        [0.0, 0.5, -0.5],
        [0.25],
        qpos,
        button_states=[1, 0],
        drawer_pos=[-0.16],
        window_pos=[0.2],
    )
    assert tokens.shape == (7, ENTITY_WIDTH)
    expected = torch.tensor(
        [
            [0.1, 0.2, 0.3, 1.0, 0.0, 0.25, 0.0, 0.5, -0.5],  # robot: position, sin / cos yaw, gripper, velocity
            [0.0] * 9,  # background
            [0.4, -0.1, 0.02, math.sin(4 * yaw), math.cos(4 * yaw), 0, 0, 0, 0],  # cube: position, sin / cos of 4 x yaw
            [1.0, 0, 0, 0, 0, 0, 0, 0, 0],
            [0.0] * 9,  # the two buttons
            [-0.16, 0, 0, 0, 0, 0, 0, 0, 0],
            [0.2, 0, 0, 0, 0, 0, 0, 0, 0],  # drawer, window
        ]
    )
    assert torch.allclose(tokens, expected, atol=1e-6)


def test_normalisation_scales_groups_of_columns_alike_and_leaves_constant_ones_alone():
    entities = ("robot", "background", "cube")
    features = torch.zeros(4, 3, ENTITY_WIDTH)
    features[:, 2, 0] = torch.tensor([0.0, 1.0, 2.0, 3.0])  # the cube moves along x only
    features[:, 0, 5] = torch.tensor([0.0, 0.0, 1.0, 1.0])  # the gripper opens and closes
    mean, scale = normalisation(features, entities)
    x_var = features[:, 2, 0].var()
    assert torch.allclose(scale[2, :3], (x_var / 3).sqrt().expand(3)), (
        "x, y, z share one scale: distances stay isotropic"
    )
    assert torch.allclose(scale[0, 5], features[:, 0, 5].var().sqrt())
    assert scale[1].tolist() == [1.0] * ENTITY_WIDTH and scale[2, 5:].tolist() == [1.0] * 4, (
        "constant columns are not scaled"
    )
    assert mean[2, 0] == 1.5
    encoder = EntityStateEncoder(mean, scale)
    tokens = encoder(features)
    assert torch.allclose(tokens.mean(0)[2, 0], torch.tensor(0.0)) and tokens[:, 1].abs().sum() == 0
    imagined = tokens + 0.01  # a model's prediction: small values where the data never varies
    projected = encoder.project(imagined)
    assert projected[:, 1].abs().sum() == 0 and projected[:, 2, 5:].abs().sum() == 0, "background and padding put back"
    assert torch.equal(projected[:, 2, :3], imagined[:, 2, :3]) and torch.equal(projected[:, 0, 5], imagined[:, 0, 5])
    assert projected[:, 2, 3:5].abs().sum() == 0, "the cube never turns here: its yaw columns are constant too"


@pytest.fixture(scope="module")
def entity_dataset(tmp_path_factory):
    """(a 2 x 24 cube-single play dataset, its entity cache name), never rendered."""
    root = tmp_path_factory.mktemp("entities") / "ds"
    collect(root, CollectionConfig("cube-single", episodes=2, episode_len=24), progress=False)
    return root, encode_entity_states(root, progress=False).name


def test_the_cache_holds_the_normalised_tokens_an_env_observes_in_the_same_state(entity_dataset):
    root, name = entity_dataset
    card = read_json(root / "slots" / name / SLOT_CARD)
    encoder, image_size, look = load_state_encoder(root, card)
    assert (image_size, look) == (None, None) and encoder.slot_shape == (3, ENTITY_WIDTH)
    assert (card["num_slots"], card["slot_dim"]) == (3, ENTITY_WIDTH) and card["source"]["entities"] == [
        "robot",
        "background",
        "cube",
    ]
    data, cache = PlayData(root), open_slots(root, name)
    env = make_env("cube-single", seed=0, render=False)
    sim = env.base_env._env.sim
    layout = EntityLayout.of(get_task("cube-single"), sim)
    for row in (0, 7, 30):
        frame = data.storage[row]
        sim.set_state(SimState(frame[keys.QPOS].double().numpy(), frame[keys.QVEL].double().numpy()))
        stored = stored_features(data, layout, torch.tensor([row]))[0]
        # A stepped frame's site positions and velocities lag its qpos by one physics substep (2 ms; mj_step computes
        # kinematics before integrating), a state put back by set_state has them up to date: sub-millimetre differences.
        assert torch.allclose(simulator_features(layout, sim), stored, atol=0.02)
        assert torch.allclose(encoder(stored), cache[SLOTS][row], atol=1e-6)
    env.close()


def test_nearby_play_seeds_read_each_chunks_start_tokens_from_the_state_cache(entity_dataset):
    from worlddp.planning.models import TrainedWorldModel

    root, name = entity_dataset
    wm = TrainedWorldModel("cube-single", root, name, {}, None, None, None, None, True)
    chunks, starts = wm.play_chunks(5, 8, starts=True)  # (8, 5, 5), (8, 3, 9)
    assert torch.equal(chunks, wm.play_chunks(5, 8)), "the same draw with and without the starts"
    data, cache = PlayData(root), open_slots(root, name)
    rows = data.chunk_rows(8, 5, seed=0)  # the models' draws use seed 0 (PRIOR_SEED)
    assert torch.equal(chunks, data.storage[rows.reshape(-1)]["action"].reshape(8, 5, 5).float())
    assert torch.equal(starts, cache[SLOTS][rows[:, 0]].float()) and starts.shape == (8, 3, ENTITY_WIDTH)


def test_a_cache_of_another_dataset_is_refused_and_an_incomplete_dataset_is_not_encoded(entity_dataset, tmp_path):
    root, name = entity_dataset
    other = tmp_path / "other"
    collect(other, CollectionConfig("cube-single", episodes=2, episode_len=24, seed=1), progress=False)
    shutil.copytree(root / "slots" / name, other / "slots" / name)
    with pytest.raises(DatasetMismatch, match="made from another dataset"):
        open_slots(other, name)
    with pytest.raises(DatasetMismatch, match="made from another dataset"):
        run_slot_card(type("Cfg", (), {"data": str(other), "slots": name})())
    card = load_card(other)  # a collection killed before its last episode was listed
    card["episode_ids"].pop()
    update_counts(card)
    write_json_atomic(other / CARD, card)
    with pytest.raises(ValueError, match="not completely collected"):
        encode_entity_states(other, progress=False)


@pytest.fixture(scope="module")
def replay_dataset(entity_dataset, tmp_path_factory):
    """A 2 x 24 action-replay dataset of ``entity_dataset``'s actions, encoded like its cache."""
    root, name = entity_dataset
    replay = tmp_path_factory.mktemp("replay") / "ds"
    config = CollectionConfig("cube-single", episodes=2, episode_len=24, seed=1, oracle="replay", replay_from=str(root))
    collect(replay, config, progress=False)
    with pytest.raises(FileNotFoundError, match="not an entity-state cache"):
        encode_entity_states(replay, progress=False, like=root)
    encode_entity_states(replay, progress=False, like=root / "slots" / name)
    return replay


def test_action_replay_repeats_train_actions_from_new_starts_into_a_cache_read_like_plays(
    entity_dataset, replay_dataset
):
    root, name = entity_dataset
    with pytest.raises(ValueError, match="needs replay_from"):
        CollectionConfig("cube-single", episodes=2, episode_len=24, oracle="replay")
    source, replayed = PlayData(root), PlayData(replay_dataset)
    policy = ActionReplayPolicy("cube-single", 1, str(root))
    for slot, episode in enumerate(replayed.episode_ids):
        from_slot = policy.source_slot(episode)
        assert from_slot in source.slots("train").tolist()
        assert torch.equal(replayed.episode_actions(slot), source.episode_actions(from_slot))
        start, source_start = replayed.storage[slot * 24][keys.CUBE_POS], source.storage[from_slot * 24][keys.CUBE_POS]
        assert not torch.allclose(start, source_start), "a new start: the cube is elsewhere"
    card, play_card = (
        read_json(replay_dataset / "slots" / name / SLOT_CARD),
        read_json(root / "slots" / name / SLOT_CARD),
    )
    assert card["source"]["normalised_like"] == play_card["source"]["dataset"]
    for column in ("mean", "scale"):
        assert card["source"][column] == play_card["source"][column], f"the play cache's {column}"
    encoder, _, _ = load_state_encoder(root, play_card)
    layout = EntityLayout.of(get_task("cube-single"), PlayEnv("cube-single", [0], 24, 0).sim)
    rows = torch.tensor([0, 13, 47])
    tokens = open_slots(replay_dataset, name)[SLOTS][rows]
    assert torch.allclose(tokens, encoder(stored_features(replayed, layout, rows)))


def test_the_world_model_trains_and_is_scored_on_action_replay_only_if_encoded_like_play(
    entity_dataset, replay_dataset, tmp_path
):
    from tests.conftest import run_script
    from worlddp.eval.world_model import evaluate_world_model

    root, name = entity_dataset
    result = run_script(
        "recipes/train.py",
        "stage=dynamics",
        f"data={root}",
        f"slots={name}",
        f"dynamics.action_replay={replay_dataset}",
        "dynamics.action_replay_fraction=0.5",
        "batch_size=4",
        "train.steps=2",
        "train.eval_every=2",
        "threads=1",
        "dynamics.depth=1",
        "dynamics.hidden=16",
        "dynamics.window=12",
        "action_encoder.hidden=16",
        "action_encoder.depth=1",
        "action_encoder.heads=2",
        f"hydra.run.dir={tmp_path / 'dyn'}",
    )
    assert result.returncode == 0, result.stderr[-3000:]
    metrics = read_json(tmp_path / "dyn" / "metrics.json")
    assert metrics["steps"] == 2 and math.isfinite(metrics["replay_error_ratio_1"])
    on_replay = evaluate_world_model(tmp_path / "dyn", None, tmp_path, 4, 5, 2, data_dir=replay_dataset)
    assert on_replay["data"] == str(replay_dataset) and math.isfinite(on_replay["planner_object_ratio_2"])
    alone = tmp_path / "alone"
    collect(alone, CollectionConfig("cube-single", episodes=2, episode_len=24, seed=2), progress=False)
    with pytest.raises(DatasetMismatch, match="encoded like"):  # no cache of that name
        evaluate_world_model(tmp_path / "dyn", None, tmp_path, 4, 5, 2, data_dir=alone)
    encode_entity_states(alone, progress=False).rename(alone / "slots" / name)  # its own normalisation, play's name
    with pytest.raises(DatasetMismatch, match=f"like={root / 'slots' / name}"):
        open_tokens_like(alone, root, name, read_json(root / "slots" / name / SLOT_CARD), "dynamics.action_replay")


def test_a_share_of_action_replay_outside_0_1_is_refused_before_training(entity_dataset, replay_dataset, tmp_path):
    from worlddp.pipeline.dry_run import composed
    from worlddp.train.world_model_stage import train_dynamics

    root, name = entity_dataset
    replay = [f"dynamics.action_replay={replay_dataset}", "dynamics.action_replay_fraction=1.0"]
    cfg = composed("train", ["stage=dynamics", f"data={root}", f"slots={name}", "dynamics.window=12", *replay])
    with pytest.raises(ValueError, match=r"a share of each batch in \(0, 1\)"):
        train_dynamics(cfg, tmp_path)
    assert not list(tmp_path.iterdir()), "nothing written"


def test_ensemble_members_train_on_the_world_models_frozen_latent_actions_and_others_are_refused(
    entity_dataset, tmp_path
):
    from worlddp.pipeline.dry_run import composed
    from worlddp.runs.loaders import load_world_model
    from worlddp.train.world_model_stage import train_dynamics

    root, name = entity_dataset
    tiny = [
        "batch_size=4",
        "train.steps=2",
        "train.eval_every=2",
        "dynamics.depth=1",
        "dynamics.hidden=16",
        "action_encoder.hidden=16",
        "action_encoder.depth=1",
        "action_encoder.heads=2",
    ]

    def train(run: str, *overrides: str) -> None:
        cfg = composed(
            "train", ["stage=dynamics", f"data={root}", f"slots={name}", "dynamics.window=12", *tiny, *overrides]
        )
        torch.manual_seed(cfg.train.seed)
        train_dynamics(cfg, tmp_path / run)

    train("main")
    train("member", f"dynamics.action_encoder_from={tmp_path / 'main'}", "train.seed=1")
    train("stranger", "train.seed=1")
    wm = load_world_model(tmp_path / "main", ensemble_runs=[tmp_path / "member"])
    member = load_world_model(tmp_path / "member").model
    for mine, theirs in zip(wm.model.encoder.state_dict().values(), member.encoder.state_dict().values()):
        assert torch.equal(mine, theirs), "the member's action encoder is the world model's, untouched"
    assert len(wm.members) == 1 and not torch.equal(
        wm.members[0].state_dict()["embed.weight"],
        wm.model.dynamics.state_dict()["embed.weight"],
    ), "a CDiT of its own"
    with pytest.raises(ValueError, match="dynamics.action_encoder_from=None, not on the latent actions"):
        load_world_model(tmp_path / "main", ensemble_runs=[tmp_path / "stranger"])
    with pytest.raises(ValueError, match="dynamics.window 12 there, 16 here"):
        train("wide", f"dynamics.action_encoder_from={tmp_path / 'main'}", "dynamics.window=16")
    assert not (tmp_path / "wide").exists(), "refused before anything was written"


def tiny_state_worlddp(task: str, encoder: EntityStateEncoder, **source_options) -> HierarchicalPolicy:
    """Untrained, tiny models on entity tokens (9-d, a 16-wide CDiT); ``source_options`` go to
    ``PlannedSubgoals``."""
    torch.manual_seed(0)
    n = len(get_task(task).entities)
    cdit = CDiT(
        CDiTConfig(num_slots=n, slot_dim=ENTITY_WIDTH, latent_dim=4, depth=1, heads=2, max_context=1, hidden=16)
    )
    cost = ObjectCentricCost(
        ContactHead(ContactHeadConfig(hidden=8, num_objects=n - 2), n * ENTITY_WIDTH), flatten_slots, 0.1
    )
    planner = ParticleFilterPlanner(LatentEnv(cdit, n - 2, cost, latent_dim=4, gap=5), 2, 1, 8, 2)
    scheduler = SubgoalScheduler(
        PlannedSubgoals(planner, DEFAULT_STAGES[task], **source_options), encoder, 3, scored=scored_objects(task)
    )
    dp = DiffusionPolicy(
        DiffusionPolicyConfig(
            num_slots=n, slot_dim=ENTITY_WIDTH, horizon=4, hidden=16, depth=1, heads=2, inference_steps=2
        )
    )
    return HierarchicalPolicy(scheduler, ChunkExecutor(dp, encoder, goal_key=SUBGOAL))


def _unit_encoder(task: str) -> EntityStateEncoder:
    shape = (len(get_task(task).entities), ENTITY_WIDTH)
    return EntityStateEncoder(torch.zeros(shape), torch.ones(shape))


@pytest.mark.parametrize("task", ["cube-single", "scene-composite"])
def test_the_hierarchical_policy_runs_on_entity_states_under_rollout_without_rendering(task, monkeypatch):
    from worlddp.envs.simulator import Simulator

    def no_rendering(*_):
        raise AssertionError("the entity-state track rendered a frame")

    monkeypatch.setattr(Simulator, "render", no_rendering)
    monkeypatch.setattr(Simulator, "render_labels", no_rendering)
    encoder = _unit_encoder(task)
    policy = tiny_state_worlddp(task, encoder)
    env = make_env(task, seed=0, budget=7, render=False)
    env.append_transform(policy.primer())
    rollout = env.rollout(7, policy)
    assert (rollout[PLAN_SECONDS].squeeze(-1) > 0).nonzero().flatten().tolist() == [0, 6]
    assert rollout[SUBGOAL].shape == (7, len(get_task(task).entities), ENTITY_WIDTH)
    assert rollout["action"].abs().max() <= 1 and np.isfinite(rollout["action"].numpy()).all()
    env.close()


def test_the_hierarchical_policy_on_entity_states_runs_in_a_collector():
    from torchrl.collectors import Collector

    encoder = _unit_encoder("cube-single")
    policy = tiny_state_worlddp("cube-single", encoder)

    def env_factory():
        env = make_env("cube-single", seed=0, budget=6, render=False)
        env.append_transform(policy.primer())
        return env

    collector = Collector(env_factory, policy, frames_per_batch=6, total_frames=12)
    batches = list(collector)
    collector.shutdown()
    assert len(batches) == 2 and all(keys.PIXELS not in b.keys() for b in batches)
    assert [int(b[PLAN_SECONDS].gt(0).sum()) for b in batches] == [1, 1], "one plan of 2 x 3 steps per 6-step episode"


def test_the_grasp_goal_puts_the_closed_gripper_at_rest_on_the_cube_and_leaves_every_other_token():
    torch.manual_seed(0)
    n = len(get_task("cube-triple").entities)  # robot, background, three cubes
    mean, scale = torch.rand(n, ENTITY_WIDTH), torch.rand(n, ENTITY_WIDTH) + 0.5
    raw = torch.rand(2, n, ENTITY_WIDTH)
    tokens = (raw - mean) / scale
    grasp = GraspGoal(EntityStateEncoder(mean, scale))(tokens, torch.tensor([0, 2]))
    robot = (grasp * scale + mean)[:, 0]  # (2, 9) in metres
    assert torch.allclose(robot[0, :3], raw[0, 2, :3]) and torch.allclose(robot[1, :3], raw[1, 4, :3])
    assert torch.allclose(robot[:, 5], torch.full((2,), GRASP_CLOSURE)) and robot[:, 6:].abs().max() < 1e-6
    assert torch.allclose(robot[:, 3:5], raw[:, 0, 3:5], atol=1e-6), "the yaw is kept"
    assert torch.equal(grasp[:, 1:], tokens[:, 1:]), "background and cubes stay where they are"


def test_the_scene_layout_places_each_button_top_and_handle_where_the_simulator_has_it():
    import mujoco

    spec = get_task("scene-direct")
    sim = spec.make_simulator(image_size=64, look="fast")
    try:
        layout = EntityLayout.of(spec, sim)
        assert layout.anchors[0] is None, "the scene's cube is reached at its centre"
        sim.arrange(np.random.default_rng(0), np.array([[0.35, 0.0, 0.02]]), np.zeros(1), [0, 1], -0.12, 0.15)
        mujoco.mj_forward(sim.model, sim.data)
        points = layout.reach_points(simulator_features(layout, sim))  # (O, 3)
        sites = ["btntop_0", "btntop_1", "drawer_handle_center", "window_handle_center"]
        for i, site in enumerate(sites, start=1):
            where = torch.tensor(sim.data.site(site).xpos, dtype=torch.float32)
            assert torch.allclose(points[i, :2], where[:2], atol=1e-4), site  # buttons: their rest height
            assert site.startswith("btntop") or torch.allclose(points[i], where, atol=1e-4), site
        assert torch.allclose(points[0], torch.tensor([0.35, 0.0, 0.02]), atol=2e-3)
        with pytest.raises(ValueError, match="EntityLayout.of"):
            EntityLayout(spec.entities, cube_qpos=layout.cube_qpos).reach_points(simulator_features(layout, sim))
    finally:
        sim.close()


def _scene_layout(spec) -> EntityLayout:
    sim = spec.make_simulator(image_size=64, look="fast")
    try:
        return EntityLayout.of(spec, sim)
    finally:
        sim.close()


def test_the_scene_grasp_goal_reaches_the_handle_turned_to_it_with_the_play_datas_closure():
    task = "scene-direct"
    encoder = _unit_encoder(task)
    spec = get_task(task)
    layout = _scene_layout(spec)
    raw = torch.zeros(2, len(spec.entities), ENTITY_WIDTH)
    raw[:, 5, 0] = torch.tensor([-0.1, 0.0])  # the drawer's slide, open 10 cm in row 0
    raw[:, 0, 3:5] = torch.tensor([math.sin(2.9), math.cos(2.9)])  # the gripper's yaw: 2.9 rad
    drawer, button = spec.objects.index("drawer"), spec.objects.index("button_1")
    goal = GraspGoal(encoder, layout)(raw.clone(), torch.tensor([drawer, button]))
    robot = goal[:, 0]
    handle = layout.reach_points(raw)[0, drawer] + torch.tensor(REACHES["drawer"].offset)
    assert torch.allclose(robot[0, :3], handle) and robot[0, 5] == pytest.approx(REACHES["drawer"].closure)
    assert torch.allclose(robot[0, 3:5], torch.tensor([math.sin(math.pi), math.cos(math.pi)]), atol=1e-6), (
        "turned to the handle's yaw, the nearer half turn"
    )
    top = torch.tensor(layout.anchors[button].point) + torch.tensor(REACHES["button"].offset)
    assert torch.allclose(robot[1, :3], top) and robot[1, 5] == pytest.approx(REACHES["button"].closure)
    assert torch.allclose(robot[1, 3:5], raw[1, 0, 3:5]), "a button is pressed at any yaw"
    assert torch.equal(goal[:, 1:], raw[:, 1:]), "every object stays where it is"


def _contact_from_closure(slots: torch.Tensor) -> torch.Tensor:
    """A stand-in contact head: (..., N, 9) unit-normalised tokens -> (..., 1), the cube held iff the gripper
    is closed past 0.3."""
    return (slots[..., 0, 5:6] > 0.3).float()


def test_grasp_first_plans_a_free_cube_towards_its_grasp_and_a_held_one_towards_the_goal(monkeypatch):
    encoder = _unit_encoder("cube-single")
    source = tiny_state_worlddp("cube-single", encoder, grasp_goal=GraspGoal(encoder))
    source = source.scheduler.source
    monkeypatch.setattr(source.planner.env.cost, "contact_probs", _contact_from_closure)
    starts = []
    source.planner.register_forward_pre_hook(lambda module, args: starts.append(args[0].clone()))
    slots, goal = torch.zeros(2, 3, ENTITY_WIDTH), torch.zeros(2, 3, ENTITY_WIDTH)
    slots[:, 2, :3] = torch.tensor([0.4, 0.1, 0.02])  # the cube; its goal is at the origin
    slots[1, 0, :3], slots[1, 0, 5] = slots[1, 2, :3], GRASP_CLOSURE  # row 1: the gripper holds it
    zeros = torch.zeros(2, dtype=torch.long)
    plan = source(slots, goal, zeros, torch.zeros(2, 3), torch.zeros(2, 3), zeros, torch.ones(2, 1))
    masks, stages = plan.target, plan.stage
    planned_goal = starts[0][GOAL_SLOTS]
    assert torch.allclose(planned_goal[0], GraspGoal(encoder)(slots[:1], zeros[:1])[0])
    assert torch.equal(planned_goal[1], goal[1]), "a held cube is planned towards the goal"
    assert masks.tolist() == [[1.0, 0.0, 1.0], [0.0, 0.0, 1.0]], "a grasp plan scores the robot and the cube"
    assert stages.tolist() == [-1, 0], "a grasp plan leaves the stage to plan again"
    assert is_grasp_plan(masks).tolist() == [True, False]


def test_grasp_first_on_the_scene_plans_a_reach_to_the_object_that_differs_from_the_goal(monkeypatch):
    task = "scene-direct"
    spec, encoder = get_task(task), _unit_encoder(task)
    layout = _scene_layout(spec)
    reach = GraspGoal(encoder, layout)
    source = tiny_state_worlddp(task, encoder, grasp_goal=reach).scheduler.source
    monkeypatch.setattr(source.planner.env.cost, "contact_probs", lambda slots: torch.zeros(*slots.shape[:-2], 5))
    starts = []
    source.planner.register_forward_pre_hook(lambda module, args: starts.append(args[0].clone()))
    slots, goal = torch.zeros(1, len(spec.entities), ENTITY_WIDTH), torch.zeros(1, len(spec.entities), ENTITY_WIDTH)
    window = spec.objects.index("window")
    goal[0, 2 + window, 0] = 0.2  # the goal: the window open
    zero, chosen = torch.zeros(1, dtype=torch.long), torch.tensor([window])
    masks = source(slots, goal, zero, torch.zeros(1, 3), torch.zeros(1, 3), chosen, torch.ones(1, 5)).target
    assert torch.allclose(starts[0][GOAL_SLOTS], reach(slots, torch.tensor([window])))
    assert is_grasp_plan(masks).tolist() == [True]


def test_grasp_first_for_named_objects_reaches_those_first_and_plans_the_others_towards_their_goal(monkeypatch):
    task = "scene-direct"
    spec, encoder = get_task(task), _unit_encoder(task)
    button, window = spec.objects.index("button_0"), spec.objects.index("window")
    reach = GraspGoal(encoder, _scene_layout(spec), first=[button])
    source = tiny_state_worlddp(task, encoder, grasp_goal=reach).scheduler.source
    monkeypatch.setattr(source.planner.env.cost, "contact_probs", lambda slots: torch.zeros(*slots.shape[:-2], 5))
    slots = torch.zeros(2, len(spec.entities), ENTITY_WIDTH)
    goal = slots.clone()
    goal[0, 2 + button, 0] = 1.0  # row 0: the button toggled
    goal[1, 2 + window, 0] = 0.2  # row 1: the window open
    zeros, chosen = torch.zeros(2, dtype=torch.long), torch.tensor([button, window])
    masks = source(slots, goal, zeros, torch.zeros(2, 3), torch.zeros(2, 3), chosen, torch.ones(2, 5)).target
    assert is_grasp_plan(masks).tolist() == [True, False], "only the named button is reached first"


def test_grasp_first_names_objects_of_the_task_and_refuses_others():
    objects = get_task("scene-direct").objects
    with pytest.raises(ValueError, match=r"\['cube_2'\] not among scene-direct's objects"):
        grasped_first("scene-direct", ["button_0", "cube_2"])
    assert grasped_first("scene-direct", True) is None, "true: every object"
    assert grasped_first("scene-direct", "drawer") == [objects.index("drawer")]
    names = ["button_1", "button_0"]
    assert grasped_first("scene-direct", names) == [objects.index(name) for name in names]


def test_a_button_or_handle_is_reached_within_three_centimetres_and_a_cube_never_by_distance():
    task = "scene-direct"
    spec = get_task(task)
    layout = _scene_layout(spec)
    reach = GraspGoal(_unit_encoder(task), layout)
    raw = torch.zeros(3, len(spec.entities), ENTITY_WIDTH)
    raw[:, 2, :3] = torch.tensor([0.35, 0.0, 0.02])  # the cube
    window = spec.objects.index("window")
    at = layout.reach_points(raw)[0, window] + torch.tensor(REACHES["window"].offset)
    raw[0, 0, :3] = at + torch.tensor([0.02, 0.0, 0.0])  # 2 cm from the window's reach position
    raw[1, 0, :3] = at + torch.tensor([0.0, 0.04, 0.0])  # 4 cm from it
    raw[2, 0, :3] = raw[2, 2, :3]  # on the cube's centre
    reached = reach.at_reach(raw)  # (3, O)
    assert reached[0].tolist() == [i == window for i in range(len(spec.objects))]
    assert not reached[1:].any(), "4 cm is not there; a cube is reached only when it is seen held"


def test_a_reach_plan_ends_at_the_reach_position_though_the_contact_head_sees_no_touch(monkeypatch):
    task = "scene-direct"
    spec, encoder = get_task(task), _unit_encoder(task)
    layout = _scene_layout(spec)
    source = tiny_state_worlddp(task, encoder, grasp_goal=GraspGoal(encoder, layout)).scheduler.source
    monkeypatch.setattr(source.planner.env.cost, "contact_probs", lambda slots: torch.zeros(*slots.shape[:-2], 5))
    drawer = spec.objects.index("drawer")
    slots = torch.zeros(2, len(spec.entities), ENTITY_WIDTH)
    slots[1, 0, :3] = layout.reach_points(slots)[1, drawer] + torch.tensor(REACHES["drawer"].offset)  # row 1: there
    reaching = grasp_mask(len(spec.entities)).expand(2, -1)
    assert source.ends_plan(slots, reaching).tolist() == [False, True]
    goal = slots.clone()
    goal[:, 2 + drawer, 0] = -0.1  # the goal: the drawer open
    zeros, chosen = torch.zeros(2, dtype=torch.long), torch.full((2,), drawer)
    masks = source(slots, goal, zeros, torch.zeros(2, 3), torch.zeros(2, 3), chosen, torch.ones(2, 5)).target
    assert is_grasp_plan(masks).tolist() == [True, False], "at the handle, the goal is planned for"


def test_a_grasp_plan_ends_at_the_first_subgoal_after_which_the_cube_is_seen_held(monkeypatch):
    encoder = _unit_encoder("cube-single")
    policy = tiny_state_worlddp("cube-single", encoder, grasp_goal=GraspGoal(encoder))
    held = [False]
    monkeypatch.setattr(
        policy.scheduler.source.planner.env.cost,
        "contact_probs",
        lambda slots: torch.full((*slots.shape[:-2], 1), float(held[0])),
    )

    def hold_after_step(step: int):
        calls = []

        def callback(env, td):
            calls.append(None)
            held[0] = len(calls) > step

        return callback

    plans, counted = [], []
    for hold_after in (2, 99):  # the cube held from the observation after step 2, or never
        held[0] = False
        env = make_env("cube-single", seed=0, budget=9, render=False)
        env.append_transform(policy.primer())
        rollout = env.rollout(9, policy, callback=hold_after_step(hold_after))
        planned = (rollout[PLAN_SECONDS].squeeze(-1) > 0).nonzero().flatten().tolist()
        plans.append((planned, is_grasp_plan(rollout[TARGET][planned]).tolist()))
        counted.append(episode_diagnostics(rollout, "cube-single")["grasp_plans"])
        env.close()
    assert plans[0] == ([0, 3], [True, False]), "held at step 3: the goal is planned for there"
    assert plans[1] == ([0, 6], [True, True]), "never held: a grasp plan runs its two subgoals, then another"
    assert counted == [1, 2], "the episode's diagnostics count its grasp plans"


def test_grasp_first_is_refused_without_a_contact_term_and_with_the_image_target():
    encoder = _unit_encoder("cube-single")
    grasp = GraspGoal(encoder)
    planner = tiny_state_worlddp("cube-single", encoder).scheduler.source.planner
    with pytest.raises(ValueError, match="cannot run with the image target"):
        PlannedSubgoals(planner, ["image"], grasp_goal=grasp)
    n = len(get_task("cube-single").entities)
    cdit = CDiT(
        CDiTConfig(num_slots=n, slot_dim=ENTITY_WIDTH, latent_dim=4, depth=1, heads=2, max_context=1, hidden=16)
    )
    blind = ParticleFilterPlanner(LatentEnv(cdit, n - 2, ObjectCentricCost(), latent_dim=4, gap=5), 2, 1, 8, 2)
    with pytest.raises(ValueError, match="give a contact run"):
        PlannedSubgoals(blind, ["all"], grasp_goal=grasp)


def _time_scaled_worlddp(task: str, encoder: EntityStateEncoder, layout: EntityLayout) -> HierarchicalPolicy:
    """The tiny entity-state policy with a second planner (3 moves of 1 step) while a slide is touched, the
    first one's 2 subgoals tracked 3 steps each elsewhere."""
    tiny = tiny_state_worlddp(task, encoder)
    far = tiny.scheduler.source
    n = len(get_task(task).entities)
    cdit = CDiT(
        CDiTConfig(num_slots=n, slot_dim=ENTITY_WIDTH, latent_dim=4, depth=1, heads=2, max_context=1, hidden=16)
    )
    near_env = LatentEnv(cdit, n - 2, far.planner.env.cost, latent_dim=4, gap=1)
    near = PlannedSubgoals(ParticleFilterPlanner(near_env, 3, 1, 8, 2), DEFAULT_STAGES[task])
    source = TimeScaledSubgoals(far, near, 3, 1, slide_objects(get_task(task).objects), GraspGoal(encoder, layout))
    scheduler = SubgoalScheduler(source, encoder, 3, scored=scored_objects(task))
    return HierarchicalPolicy(scheduler, tiny.executor)


@pytest.mark.parametrize("touched_after", [2, 99])
def test_subgoals_switch_to_the_short_time_scale_at_the_observation_that_sees_a_handle_touched(
    touched_after, monkeypatch
):
    task = "scene-direct"
    spec, encoder = get_task(task), _unit_encoder(task)
    policy = _time_scaled_worlddp(task, encoder, _scene_layout(spec))
    drawer = spec.objects.index("drawer")
    touched = [False]

    def contact(slots):
        probs = torch.zeros(*slots.shape[:-2], len(spec.objects))
        probs[..., drawer] = float(touched[0])
        return probs

    monkeypatch.setattr(policy.scheduler.source.far.planner.env.cost, "contact_probs", contact)
    calls = []

    def touch_after(env, td):
        calls.append(None)
        touched[0] = len(calls) > touched_after

    env = make_env(task, seed=0, budget=10, render=False)
    env.append_transform(policy.primer())
    rollout = env.rollout(10, policy, callback=touch_after)
    env.close()
    planned = (rollout[PLAN_SECONDS].squeeze(-1) > 0).nonzero().flatten().tolist()
    steps, length = rollout[SUBGOAL_STEPS].flatten().tolist(), rollout[PLAN_LENGTH].flatten().tolist()
    if touched_after == 2:
        assert planned == [0, 3, 6, 9], "touched from step 3's observation on: a 3 x 1-step plan each 3 steps"
        assert steps == [3] * 3 + [1] * 7 and length == [2] * 3 + [3] * 7
    else:
        assert planned == [0, 6] and steps == [3] * 10 and length == [2] * 10, "never touched: 2 x 3-step plans"
    assert torch.equal(rollout[PLANNED][0][2], rollout[PLANNED][0][1]), "the shorter plan repeats its last subgoal"
    assert episode_diagnostics(rollout, task)["plan_steps"] == [steps[t] for t in planned]


def test_time_scaled_subgoals_are_refused_without_a_slide_or_with_a_near_scale_not_shorter():
    task = "scene-direct"
    spec, encoder = get_task(task), _unit_encoder(task)
    source = tiny_state_worlddp(task, encoder).scheduler.source
    reach = GraspGoal(encoder, _scene_layout(spec))
    with pytest.raises(ValueError, match="no drawer or window"):
        TimeScaledSubgoals(source, source, 33, 16, slide_objects(get_task("cube-triple").objects), reach)
    with pytest.raises(ValueError, match="must be shorter than the far one"):
        TimeScaledSubgoals(source, source, 16, 16, slide_objects(spec.objects), reach)
    assert slide_objects(spec.objects) == [spec.objects.index("drawer"), spec.objects.index("window")]


def test_a_slide_moved_while_the_arm_ends_away_from_its_handle_pays_twice_its_move_and_with_the_arm_nothing():
    task = "scene-direct"
    spec, encoder = get_task(task), _unit_encoder(task)
    layout = _scene_layout(spec)
    reach = GraspGoal(encoder, layout)
    drawer = spec.objects.index("drawer")
    coupling = SlideCoupling(reach, slide_objects(spec.objects), limit=0.08)
    before = torch.zeros(3, len(spec.entities), ENTITY_WIDTH)
    after = before.clone()
    after[:, 2 + drawer, 0] = -0.1  # the drawer slides 10 cm open in every row
    handle = layout.reach_points(after)[:, drawer]  # (3, 3)
    after[0, 0, :3] = handle[0] + torch.tensor([0.0, 0.05, 0.0])  # row 0: the arm ends 5 cm from the handle
    after[1, 0, :3] = handle[1] + torch.tensor([0.0, 0.2, 0.0])  # row 1: 20 cm away
    after[2, 0, :3], after[2, 2 + drawer, 0] = handle[2] + 0.2, 0.0  # row 2: away, but the drawer stays
    moved = (after - before)[1, 2 + drawer].pow(2).mean()
    assert torch.allclose(coupling(before, after).squeeze(-1), torch.tensor([0.0, 2 * float(moved), 0.0]))
    cost = ObjectCentricCost(move_penalty=coupling)
    assert cost.uses_motion and torch.equal(cost.motion_penalty(before, after), coupling(before, after))
    with pytest.raises(ValueError, match="no drawer or window"):
        SlideCoupling(reach, [], limit=0.08)


def test_the_report_puts_the_four_tasks_in_the_papers_layout_beside_its_numbers():
    from worlddp.eval.report import PAPER_COLUMNS, paper_layout_table

    base = {"method": "worlddp", "planner": "pf", "suite_kind": "trajectory", "episodes": 50}
    runs = [
        base | {"task": "cube-single", "success": 0.62},
        base
        | {
            "task": "cube-triple",
            "success": 0.1,
            "at_least_1_cubes": 0.9,
            "at_least_2_cubes": 0.4,
            "at_least_3_cubes": 0.1,
        },
        base
        | {
            "task": "scene-direct",
            "success": 0.5,
            "success_button": 0.75,
            "success_drawer": 0.5,
            "success_window": None,
        },
        base | {"task": "scene-composite", "success": 0.0, "button_press": 0.25},
        base | {"task": "cube-single", "success": 0.99, "suite_kind": "layout"},  # not the paper's protocol: left out
        {"method": "dp", "policy_horizon": 40, "suite_kind": "trajectory", "task": "cube-single", "success": 0.3},
    ]
    lines = {line.split(" | ")[0].strip("| "): line for line in paper_layout_table(runs).splitlines()}
    assert lines["method"].count("|") == len(PAPER_COLUMNS) + 2
    cells = "62 (72) | 90 (100) | 40 (72) | 10 (30) | 75 (81.25) | 50 (76.47) | – (64.71) | 50 (74) | 25 (60) | 0 (20)"
    assert lines["WorldDP"] == f"| WorldDP | {cells} |"
    assert lines["DP40"].startswith("| DP40 | 30 (0) | – (42) |")
    assert lines["LeWM"].startswith("| LeWM | – (0) |"), "the paper's rows without runs of ours stay, for comparison"
