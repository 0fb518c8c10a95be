"""The hierarchical WorldDP policy under TorchRL rollouts and collectors, its replanning and stage order,
and the evaluation harness (one worker = two workers). The evaluate and report recipes run end to end
in tests/test_pipeline.py."""

from __future__ import annotations

import pytest
import torch

from worlddp.envs import TASKS, get_task, make_env
from worlddp.eval.diagnostics import episode_diagnostics
from worlddp.eval.harness import Method, rerun_episode, run_episodes
from worlddp.modules.backbones import make_backbone
from worlddp.modules.diffusion import DiffusionPolicy, DiffusionPolicyConfig
from worlddp.modules.dynamics import CDiT, CDiTConfig, ContactHead, ContactHeadConfig
from worlddp.modules.oce import ObjectCentricEncoder, OCEConfig
from worlddp.modules.state_encoders import SlotEncoder
from worlddp.modules.world_model import flatten_slots
from worlddp.planning import ObjectCentricCost, ParticleFilterPlanner
from worlddp.planning.latent_env import CONTACT_REF, LatentEnv
from worlddp.policy import ChunkExecutor
from worlddp.policy.hierarchical import (
    HierarchicalPolicy,
    PlannedSubgoals,
    SubgoalScheduler,
    imagined_over_observed,
    scored_objects,
)
from worlddp.policy.keys import (
    CHOSEN,
    INDEX,
    PLAN_SECONDS,
    PLANNED,
    STAGE,
    SUBGOAL,
    TARGET,
    TRACKING,
)

SIZE, DIM = 32, 8


def tiny_worlddp(
    task: str, stages=None, steps_per_subgoal: int = 3, horizon: int = 2, behind_ratio=None, **source_options
) -> HierarchicalPolicy:
    """Untrained, tiny models of the right shapes for ``task`` (32 px images, 8-d slots); ``source_options``
    go to ``PlannedSubgoals``."""
    torch.manual_seed(0)
    n = len(get_task(task).entities)
    backbone = make_backbone("pixels", 4)
    oce = ObjectCentricEncoder(
        OCEConfig(
            num_slots=n,
            slot_dim=DIM,
            feature_dim=backbone.feature_dim,
            num_patches=(SIZE // 4) ** 2,
            attention_dim=16,
            decoder_hidden=16,
            decoder_layers=1,
        )
    )
    encoder = SlotEncoder(backbone.module, oce)
    cdit = CDiT(CDiTConfig(num_slots=n, slot_dim=DIM, latent_dim=4, depth=1, heads=2, max_context=1))
    cost = ObjectCentricCost(ContactHead(ContactHeadConfig(hidden=8, num_objects=n - 2), n * DIM), flatten_slots, 0.1)
    planner = ParticleFilterPlanner(LatentEnv(cdit, n - 2, cost, latent_dim=4, gap=5), horizon, 1, 8, 2)
    from worlddp.policy.hierarchical import DEFAULT_STAGES

    source = PlannedSubgoals(planner, stages or DEFAULT_STAGES[task], **source_options)
    scheduler = SubgoalScheduler(
        source, encoder, steps_per_subgoal, behind_ratio=behind_ratio, scored=scored_objects(task)
    )
    dp = DiffusionPolicy(
        DiffusionPolicyConfig(num_slots=n, slot_dim=DIM, horizon=4, hidden=16, depth=1, heads=2, inference_steps=2)
    )
    return HierarchicalPolicy(scheduler, ChunkExecutor(dp, encoder, goal_key=SUBGOAL))


def tiny_env(task: str, policy: HierarchicalPolicy, budget: int):
    env = make_env(task, image_size=SIZE, look="fast", seed=0, budget=budget, render_masks=False)
    env.append_transform(policy.primer())
    return env


@pytest.mark.parametrize("task", list(TASKS))
def test_the_policy_runs_under_rollout_and_replans_exactly_when_the_subgoals_run_out(task):
    policy = tiny_worlddp(task)  # T = 2 subgoals of 3 steps each: a plan every 6 steps
    env = tiny_env(task, policy, budget=13)
    rollout = env.rollout(13, policy)
    planned = (rollout[PLAN_SECONDS].squeeze(-1) > 0).nonzero().flatten().tolist()
    assert planned == [0, 6, 12]
    assert rollout[INDEX].flatten().tolist()[:7] == [0, 0, 1, 1, 1, 2, 0], "index after each step (2 = none left)"
    assert rollout["action"].shape == (13, 5) and rollout["action"].abs().max() <= 1
    env.close()


def test_cube_triple_plans_one_cube_per_stage_in_the_configured_order():
    policy = tiny_worlddp("cube-triple", stages=[2, 0, 1], steps_per_subgoal=1, horizon=1)  # a plan every step
    env = tiny_env("cube-triple", policy, budget=5)
    rollout = env.rollout(5, policy)
    targets = rollout[TARGET].argmax(-1).tolist()  # the slot each plan's cost looked at (objects start at slot 2)
    assert targets == [4, 2, 3, 4, 2]
    assert rollout[STAGE].flatten().tolist() == [1, 2, 3, 4, 5]
    env.close()


def test_each_subgoal_of_a_plan_is_tracked_for_its_steps_and_every_one_runs_inside_the_budget():
    policy = tiny_worlddp("cube-single", steps_per_subgoal=4, horizon=3)  # T x steps = 12 = the budget
    env = tiny_env("cube-single", policy, budget=12)
    rollout = env.rollout(12, policy)
    assert (rollout[PLAN_SECONDS].squeeze(-1) > 0).nonzero().flatten().tolist() == [0]
    assert rollout[INDEX].flatten().tolist() == [0, 0, 0, 1, 1, 1, 1, 2, 2, 2, 2, 3], (
        "the subgoal index after each step"
    )
    assert torch.equal(rollout[SUBGOAL][9], rollout[PLANNED][9][2]), "step 9 tracks the third subgoal"
    ended = (rollout[TRACKING].abs().sum(-1) > 0).nonzero().flatten().tolist()
    assert ended == [4, 8], "a subgoal's tracking is measured on the observation after its last step"
    env.close()


def test_tracking_that_falls_behind_replans_from_the_observation():
    policy = tiny_worlddp(
        "cube-single", steps_per_subgoal=4, horizon=3, behind_ratio=1e-9
    )  # every subgoal counts as missed
    env = tiny_env("cube-single", policy, budget=12)
    rollout = env.rollout(12, policy)
    assert (rollout[PLAN_SECONDS].squeeze(-1) > 0).nonzero().flatten().tolist() == [0, 4, 8]
    assert (rollout[TRACKING][[4, 8], 0] > 0).all()
    env.close()


def test_the_scene_direct_target_is_chosen_once_per_episode_among_the_scored_objects():
    policy = tiny_worlddp("scene-direct", steps_per_subgoal=1, horizon=1)  # a plan every step, the arm moving
    env = tiny_env("scene-direct", policy, budget=6)
    rollout = env.rollout(6, policy)
    chosen = rollout[CHOSEN].flatten().tolist()
    assert len(set(chosen)) == 1 and chosen[0] in scored_objects("scene-direct") and chosen[0] != 0, (
        "never the unscored cube"
    )
    assert rollout[TARGET].argmax(-1).tolist() == [2 + chosen[0]] * 6
    env.close()


def test_placed_cubes_are_skipped():
    source = tiny_worlddp("cube-triple", skip_placed=True).scheduler.source
    goal = torch.zeros(5, DIM)
    slots = goal.clone()
    slots[2:] += 1.0  # every cube away from its goal ...
    slots[2] = 0.0  # ... but cube 0, already placed
    start_distance = torch.ones(3)
    assert source._next_unplaced(0, slots, goal, 0, start_distance) == 1
    assert source._next_unplaced(2, slots, goal, 0, start_distance) == 2
    assert source._next_unplaced(0, goal, goal, 0, start_distance) == 0, "all placed: the stage stands"


@pytest.mark.parametrize("skip_placed", [False, True])
def test_composite_plans_past_placed_buttons_only_with_skip_placed(skip_placed):
    source = tiny_worlddp("scene-composite", skip_placed=skip_placed).scheduler.source
    goal = torch.zeros(1, 7, DIM)  # robot, background, cube, button_0, button_1, drawer, window
    slots = goal.clone()
    slots[:, 5] += 1.0  # the buttons match the goal; the drawer does not
    plan = source(
        slots,
        goal,
        torch.zeros(1, dtype=torch.long),  # the buttons' stage is next
        torch.zeros(1, 3),
        torch.zeros(1, 3),
        torch.zeros(1, dtype=torch.long),
        torch.ones(1, 5),
    )
    mask, stage = plan.target, plan.stage
    planned = [5, 6] if skip_placed else [3, 4]  # the slides' tokens, or the buttons'
    assert mask[0].nonzero().flatten().tolist() == planned
    assert stage.tolist() == ([1] if skip_placed else [0])


@pytest.mark.parametrize("leave_placed", [False, True])
def test_a_placed_object_is_left_alone_only_with_leave_placed(leave_placed):
    source = tiny_worlddp("cube-single", leave_placed=leave_placed).scheduler.source
    references = []
    source.planner.register_forward_pre_hook(lambda module, args: references.append(args[0][CONTACT_REF]))
    goal = torch.zeros(1, 3, DIM)  # robot, background, cube
    away, placed = goal.clone(), goal.clone()
    away[:, 2] += 1.0
    placed[:, 0] += 1.0  # only the arm differs from the goal
    for slots in (away, placed):
        source(
            slots,
            goal,
            torch.zeros(1, dtype=torch.long),
            torch.zeros(1, 3),
            torch.zeros(1, 3),
            torch.zeros(1, dtype=torch.long),
            torch.ones(1, 1),
        )
    assert references[0].tolist() == [[1.0]], "a cube away from its goal is the one to touch"
    assert references[1].tolist() == ([[0.0]] if leave_placed else [[1.0]])


def test_the_plan_ratio_is_taken_only_while_the_target_is_away_from_its_goal():
    goal = torch.zeros(2, 3, DIM)  # robot, background, cube
    target = torch.tensor([[0.0, 0.0, 1.0]] * 2)
    observed, imagined = goal.clone(), goal.clone()
    observed[0, 2] += 1.0  # away: cost 1
    observed[1, 2] += 0.01  # placed: cost 1e-4, within 0.1 of the start distance
    imagined[:, 2] += 0.5  # cost 0.25
    ratios = imagined_over_observed(imagined, observed, goal, target, torch.ones(2, 1))
    assert ratios.tolist() == [[0.25], [0.0]], "a placed target's near-zero cost gives no ratio, not 2 500"


def test_the_policy_state_persists_under_a_collector():
    from torchrl.collectors import Collector

    policy = tiny_worlddp("cube-single")
    collector = Collector(
        lambda: tiny_env("cube-single", policy, budget=8), policy, frames_per_batch=5, total_frames=10
    )
    batches = list(collector)
    collector.shutdown()
    planned = (torch.cat([b[PLAN_SECONDS] for b in batches]).squeeze(-1) > 0).nonzero().flatten().tolist()
    assert planned == [0, 6, 8], "replans after 6 steps, and again when the second episode starts at frame 8"


def _untimed(records: list[dict]) -> list[dict]:
    """Episode records without their planning times (which differ run to run), with the plan counts."""
    return [{k: v for k, v in r.items() if k != "plan_seconds"} | {"plans": len(r["plan_seconds"])} for r in records]


def test_two_workers_give_the_numbers_of_one_locally_and_over_torch_distributed():
    from worlddp.envs.suites import generate_suite

    policy = tiny_worlddp("cube-single")
    method = Method("worlddp", "cube-single", policy, policy.primer(), SIZE, "fast", decode_subgoal=lambda slots: slots)
    suite = generate_suite("cube-single", 3, seed=5)
    one, _ = run_episodes(method, suite, budget=7, workers=1, seed=3)
    two, _ = run_episodes(method, suite, budget=7, workers=2, seed=3)
    distributed, _ = run_episodes(method, suite, budget=7, workers=2, seed=3, backend="distributed", device="cpu")
    assert [r["episode"] for r in one] == [0, 1, 2]
    assert _untimed(one) == _untimed(two) == _untimed(distributed)


def test_an_episode_rerun_alone_is_the_one_an_evaluation_recorded():
    from worlddp.envs.suites import generate_suite

    policy = tiny_worlddp("cube-single")
    method = Method("worlddp", "cube-single", policy, policy.primer(), SIZE, "fast", decode_subgoal=lambda slots: slots)
    suite = generate_suite("cube-single", 3, seed=5)
    records, _ = run_episodes(method, suite, budget=7, workers=2, seed=3, progress=False)
    again = episode_diagnostics(rerun_episode(method, suite, 7, 2, seed=3), "cube-single")
    assert again["distance_curve"] == records[2]["distance_curve"]
    assert again["distance_curve"] != records[1]["distance_curve"], "another episode moves otherwise"
    assert rerun_episode(method, suite, 7, 2, seed=3, steps=2).shape == (2,)


def test_the_ray_backend_gives_the_numbers_of_one_worker():
    """Runs where Ray is installed (pip install -e ".[distributed]"); the CI installs only the test extra."""
    pytest.importorskip("ray")
    from worlddp.envs.suites import generate_suite

    policy = tiny_worlddp("cube-single")
    method = Method("worlddp", "cube-single", policy, policy.primer(), SIZE, "fast")
    suite = generate_suite("cube-single", 3, seed=5)
    one, _ = run_episodes(method, suite, budget=7, workers=1, seed=3, progress=False)
    ray, _ = run_episodes(method, suite, budget=7, workers=2, seed=3, backend="ray", progress=False)
    assert _untimed(one) == _untimed(ray)


def _count_calls(module: torch.nn.Module) -> list[int]:
    """A counter of ``module``'s forward calls (a forward hook)."""
    calls = [0]
    module.register_forward_hook(lambda *_: calls.__setitem__(0, calls[0] + 1))
    return calls


@pytest.mark.parametrize("task", ["cube-single", "scene-composite"])
def test_each_frame_goes_through_the_backbone_and_the_oce_at_most_once_per_env_step(task):
    policy = tiny_worlddp(task, steps_per_subgoal=3, horizon=2)  # subgoal ends, replans and DP chunks all fall on steps
    encoder = policy.scheduler.encoder
    backbone_calls, oce_calls = _count_calls(encoder.backbone), _count_calls(encoder.oce)
    env = tiny_env(task, policy, budget=20)
    seen = []  # backbone calls after each env step
    rollout = env.rollout(20, policy, callback=lambda *_: seen.append(backbone_calls[0]))  # not after the last step
    seen.append(backbone_calls[0])
    per_step = [b - a for a, b in zip([0, *seen], seen)]
    assert (rollout[PLAN_SECONDS].squeeze(-1) > 0).sum() >= 3, "it planned (and so observed) several times"
    assert max(per_step) == 1 and oce_calls[0] == backbone_calls[0], per_step
    env.close()


def test_the_diffusion_policy_alone_encodes_once_per_step_too():
    policy = tiny_worlddp("cube-single")
    executor = ChunkExecutor(
        policy.executor.policy,
        SlotEncoder(policy.scheduler.encoder.backbone, policy.scheduler.encoder.oce),
        replan_every=1,
    )
    calls, seen = _count_calls(executor.encoder.oce), []
    env = make_env("cube-single", image_size=SIZE, look="fast", seed=0, budget=6, render_masks=False)
    env.append_transform(executor.primer())
    env.rollout(6, executor, callback=lambda *_: seen.append(calls[0]))  # not after the last step
    assert [*seen, calls[0]] == [1, 2, 3, 4, 5, 6], (
        "a chunk every step: one call each, the goal frame batched with the first"
    )
    env.close()
