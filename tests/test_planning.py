"""Planning: the object-centric cost, the latent env, the particle filter, CEM / MPPI and the seeds, on
toy world models whose optima are known."""

from __future__ import annotations

import pytest
import torch
import torch.nn as nn
from tensordict import TensorDict

from worlddp.envs.simulator import TRANSLATION_PER_UNIT
from worlddp.modules.dynamics import ActionEncoder, ActionEncoderConfig, CDiTConfig
from worlddp.planning import (
    PARTICLES,
    PLAN,
    PLAN_COST,
    SUBGOALS,
    CEMPlanner,
    MPPIPlanner,
    ObjectCentricCost,
    ParticleFilterPlanner,
    PlannerConfig,
    make_planner,
    planning_start,
    select_targets,
)
from worlddp.planning.latent_env import COST, HISTORY, LatentEnv
from worlddp.planning.seeds import (
    WORKSPACE,
    KeypointSeeds,
    latin_hypercube,
)


class ToyDynamics(nn.Module):
    """Moves the first object slot by effect(latent action); robot and background stay put."""

    def __init__(self, slot_dim: int, latent_dim: int, effect):
        super().__init__()
        self.cfg = CDiTConfig(num_slots=3, slot_dim=slot_dim, latent_dim=latent_dim, max_context=1)
        self.effect = effect

    def rollout(self, history, latents, gaps):
        nxt = history[:, -1:].clone()
        nxt[:, 0, 2] += self.effect(latents[:, 0])
        return nxt


def toy_start(goal_offset: torch.Tensor, batch=()) -> TensorDict:
    d = goal_offset.shape[-1]
    slots = torch.zeros(*batch, 1, 3, d)
    goal = torch.zeros(*batch, 3, d)
    goal[..., 2, :] = goal_offset
    mask, ref = select_targets(slots[..., -1, :, :], goal, "all")
    return planning_start(slots, goal, mask, ref)


def linear_env() -> LatentEnv:
    return LatentEnv(ToyDynamics(4, 4, lambda a: 0.5 * a), num_objects=1, latent_dim=4)


GOAL = torch.tensor([2.0, -1.0, 1.5, 0.5])


def test_pf_and_cem_reach_the_optimum_of_a_quadratic_cost_far_below_random_sampling():
    env = linear_env()
    start = toy_start(GOAL)
    torch.manual_seed(0)
    random = torch.randn(1, 20 * 200, 3, 4)  # the same budget of random sequences
    returns, _ = ParticleFilterPlanner(env, 3, 1, 4000, 1).evaluate(start.unsqueeze(0), random)
    random_costs = (GOAL.pow(2).mean() - returns).squeeze(0)
    for planner in (ParticleFilterPlanner(env, 3, 20, 200, 10, sigma=0.5), CEMPlanner(env, 3, 20, 200, 10)):
        out = planner(start.clone())
        assert out[PLAN_COST].item() < 0.02 * random_costs.mean().item(), type(planner).__name__
        assert out[PLAN_COST].item() < 0.2 * random_costs.min().item(), type(planner).__name__


def test_the_particle_filter_with_the_papers_constant_sigma_keeps_both_optima_of_a_two_mode_problem():
    # the object moves by a^2: reaching +1 takes a = +1 or a = -1, equally good. An annealed sigma (the
    # default) refines the best mode instead and may drop the other: precision for multi-modality.
    env = LatentEnv(ToyDynamics(1, 1, lambda a: a.pow(2)), num_objects=1, latent_dim=1)
    start = toy_start(torch.tensor([1.0]))
    start.set("init_means", torch.linspace(-2, 2, 10).reshape(10, 1, 1))  # seeds spread over the space
    torch.manual_seed(0)
    out = ParticleFilterPlanner(
        env, planning_horizon=1, optim_steps=8, num_candidates=200, top_k=10, sigma=0.2, anneal=1.0
    )(start)
    particles = out[PARTICLES].flatten()
    assert (particles.abs() - 1).abs().max() < 0.1, particles
    assert (particles > 0).any() and (particles < 0).any(), f"one mode was lost: {particles}"


def test_cem_and_mppi_take_the_same_steps_as_torchrls_planners():
    from torchrl.modules import CEMPlanner as TorchRLCEM
    from torchrl.modules import MPPIPlanner as TorchRLMPPI

    class ReturnAsAdvantage(nn.Module):
        def forward(self, td):
            reward = td["next", "reward"]  # (*B, K, T, 1)
            return td.set("advantage", reward.flip(-2).cumsum(-2).flip(-2))  # reward-to-go

    env = linear_env()
    for batch in ((), (3,)):
        start = toy_start(GOAL.expand(*batch, 4), batch)
        torch.manual_seed(5)
        expected = TorchRLCEM(env, 3, 4, 32, 5)(start.clone())["action"]
        torch.manual_seed(5)
        assert torch.allclose(CEMPlanner(env, 3, 4, 32, 5)(start.clone())["action"], expected, atol=1e-6)
        torch.manual_seed(5)
        expected = TorchRLMPPI(env, ReturnAsAdvantage(), 2.0, 3, 4, 32, 5)(start.clone())["action"]
        torch.manual_seed(5)
        assert torch.allclose(
            MPPIPlanner(env, 3, 4, 32, 5, temperature=2.0, standardize=False)(start.clone())["action"],
            expected,
            atol=1e-5,
        )


@pytest.mark.parametrize("name", ["pf", "cem", "mppi"])
def test_subgoals_and_cost_are_those_of_the_returned_sequence(name):
    env = linear_env()
    start = toy_start(GOAL.expand(2, 4), (2,))
    planner = make_planner(PlannerConfig(name=name, planning_horizon=3, num_candidates=64, top_k=4, optim_steps=3), env)
    out = planner(start.clone())
    assert out[PLAN].shape == (2, 3, 4) and out[SUBGOALS].shape == (2, 3, 3, 4) and out[PLAN_COST].shape == (2, 1)
    assert torch.equal(out["action"], out[PLAN][:, 0])
    td = start.clone()
    for t in range(3):  # replay the plan step by step
        td = env.step(td.set("action", out[PLAN][:, t]))["next"]
        assert torch.allclose(td[HISTORY][:, -1], out[SUBGOALS][:, t], atol=1e-6)
    assert torch.allclose(td[COST], out[PLAN_COST], atol=1e-6)


def test_contact_term_rewards_touching_the_target_and_telescopes_with_the_running_maximum():
    class Touch(nn.Module):  # logits: high for object 0 when its slot's first coordinate is above 1
        def forward(self, flat):
            slots = flat.reshape(-1, 4, 2)
            return torch.stack([8 * (slots[:, 2, 0] - 1), torch.full_like(slots[:, 2, 0], -8.0)], dim=-1)

    def effect(a):
        return a

    dyn = ToyDynamics(2, 2, effect)
    dyn.cfg = CDiTConfig(num_slots=4, slot_dim=2, latent_dim=2, max_context=1)
    cost = ObjectCentricCost(Touch(), lambda s: s.flatten(-2), lambda_plan=1.0)
    env = LatentEnv(dyn, num_objects=2, cost=cost, latent_dim=2)
    slots, goal = torch.zeros(1, 1, 4, 2), torch.zeros(1, 4, 2)
    mask, ref = select_targets(slots[:, -1], goal, 0)
    assert mask.tolist() == [[0, 0, 1, 0]] and ref.tolist() == [[1, 0]]
    start = planning_start(slots, goal, mask, ref)
    # out to x=2 (contact) and back: the slot ends where it started, but the contact was made
    there_and_back = torch.tensor([[[2.0, 0.0], [-2.0, 0.0]]])
    stay = torch.zeros(1, 2, 2)
    costs = {}
    for name, actions in (("touch", there_and_back), ("stay", stay)):
        td, total = start.clone(), 0.0
        for t in range(2):
            td = env.step(td.set("action", actions[:, t]))
            total += td["next", "reward"].item()
            td = td["next"]
        costs[name] = td[COST].item()
        first = env.cost(slots[:, -1], start["contact_max"], goal, mask, ref).item()
        assert total == pytest.approx(first - costs[name], abs=1e-5)
    assert costs["touch"] < costs["stay"]
    assert td["contact_max"].shape == (1, 2)


def test_motion_penalty_charges_object_moves_that_start_without_contact_and_the_reward_still_adds_up():
    class Touch(nn.Module):  # logits: object 0 is touched when its slot's first coordinate is above 1
        def forward(self, flat):
            slots = flat.reshape(-1, 4, 2)
            return torch.stack([8 * (slots[:, 2, 0] - 1), torch.full_like(slots[:, 2, 0], -8.0)], dim=-1)

    dyn = ToyDynamics(2, 2, lambda a: a)
    dyn.cfg = CDiTConfig(num_slots=4, slot_dim=2, latent_dim=2, max_context=1)
    cost = ObjectCentricCost(Touch(), lambda s: s.flatten(-2), lambda_plan=0.0, lambda_motion=3.0)
    env = LatentEnv(dyn, num_objects=2, cost=cost, latent_dim=2)
    slots, goal = torch.zeros(1, 1, 4, 2), torch.zeros(1, 4, 2)
    goal[:, 2, 0] = 2.0
    mask, ref = select_targets(slots[:, -1], goal, 0)
    td = planning_start(slots, goal, mask, ref)
    first_cost = env.cost(slots[:, -1], td["contact_max"], goal, mask, ref).item()
    total, penalties = 0.0, []
    for action in ([2.0, 0.0], [-2.0, 0.0]):  # out of contact to x=2, then back from x=2 (in contact)
        before = td[HISTORY][:, -1].clone()
        p_before = torch.sigmoid(8 * (before[:, 2, 0] - 1)).item()
        td = env.step(td.set("action", torch.tensor([action])))
        # object 0's slot moved 2 in one of its 2 coordinates (mean squared move 2), object 1 not: mean over 2
        penalties.append(3.0 * 2.0 * (1 - p_before) / 2)
        total += td["next", "reward"].item()
        td = td["next"]
    assert penalties[0] == pytest.approx(3.0, rel=1e-3) and penalties[1] < 1e-2
    assert total == pytest.approx(first_cost - td[COST].item() - sum(penalties), abs=1e-5)
    assert "_motion_penalty" not in td.keys() and "_before" not in td.keys()
    with pytest.raises(ValueError, match="no contact head"):
        ObjectCentricCost(lambda_motion=1.0)
    with pytest.raises(ValueError, match="not robot, background and object slots"):
        LatentEnv(dyn, num_objects=2, cost=cost, latent_dim=2, object_tokens=False)


def test_running_cost_ranks_plans_by_every_imagined_frame_and_prefers_reaching_the_goal_early():
    goal = torch.tensor([1.0, 0.0])
    terminal, running = (
        LatentEnv(ToyDynamics(2, 2, lambda a: a), num_objects=1, latent_dim=2, running_cost=flag)
        for flag in (False, True)
    )
    early, late = torch.tensor([[[1.0, 0.0], [0.0, 0.0]]]), torch.tensor([[[0.0, 0.0], [1.0, 0.0]]])
    returns = {}
    for name, env in (("terminal", terminal), ("running", running)):
        costs = ParticleFilterPlanner(env, 2, 1, 2, 1).evaluate(
            toy_start(goal).unsqueeze(0), torch.cat([early, late])[None]
        )[0]
        returns[name] = costs.squeeze(0).tolist()  # (early, late)
    # both end on the goal: equal under the terminal cost (start cost 0.5 - end cost 0), while the running
    # return is minus each frame's cost summed: 0 + 0 for the early plan, 0.5 + 0 for the late one
    assert returns["terminal"] == pytest.approx([0.5, 0.5])
    assert returns["running"] == pytest.approx([0.0, -0.5])
    torch.manual_seed(0)
    out = ParticleFilterPlanner(running, 2, 10, 200, 10, sigma=0.5)(toy_start(goal))
    first = out[SUBGOALS][0, 2]  # the first imagined frame's object slot
    assert (first - goal).pow(2).mean().item() < 0.01, first


def test_an_ensemble_charges_each_frame_the_least_favourable_members_cost_and_the_planner_avoids_phantom_moves():
    goal = torch.tensor([1.0])

    def env(*member_effects, running_cost=True):
        members = [ToyDynamics(1, 1, effect) for effect in member_effects]
        return LatentEnv(ToyDynamics(1, 1, lambda a: a), 1, latent_dim=1, running_cost=running_cost, members=members)

    def returns(latent_env):  # (jump, steady) of T = 2
        jump, steady = torch.tensor([[[1.0], [0.0]]]), torch.tensor([[[0.5], [0.5]]])
        out = ParticleFilterPlanner(latent_env, 2, 1, 2, 1).evaluate(toy_start(goal), torch.cat([jump, steady]))
        return out[0].tolist()

    def doubts_big_moves(a):
        return a * (a.abs() <= 0.6)

    # the world model alone: the jump is at the goal after one move (costs 0 + 0), the steady plan after two (0.25 + 0)
    assert returns(env()) == pytest.approx([0.0, -0.25])
    assert returns(env(lambda a: a)) == pytest.approx([0.0, -0.25]), "a member that agrees changes nothing"
    # a member for which a move of 1 does nothing: the jump's first frame costs (1 - 0)^2 under it
    assert returns(env(doubts_big_moves)) == pytest.approx([-1.0, -0.25])
    torch.manual_seed(0)
    out = ParticleFilterPlanner(env(doubts_big_moves), 2, 10, 200, 10, sigma=0.5)(toy_start(goal))
    moves = out[PLAN].flatten()
    assert moves.abs().max() <= 0.6 and moves.sum().item() == pytest.approx(1.0, abs=0.05), moves
    assert "_start_history" not in out.keys()
    with pytest.raises(ValueError, match="running_cost=true"):
        env(lambda a: a, running_cost=False)
    wide = ToyDynamics(2, 2, lambda a: a)
    with pytest.raises(ValueError, match="members are trained on the world model's own cache"):
        LatentEnv(ToyDynamics(1, 1, lambda a: a), 1, latent_dim=1, running_cost=True, members=[wide])


def test_target_selection():
    start = torch.zeros(4, 8)[None].expand(2, 4, 8).clone()
    goal = start.clone()
    goal[0, 3] += 1.0  # object 1 moves in the first pair
    goal[1, 2] += 1.0  # object 0 in the second
    mask, ref = select_targets(start, goal, "most_changed")
    assert ref.tolist() == [[0, 1], [1, 0]] and mask.tolist() == [[0, 0, 0, 1], [0, 0, 1, 0]]
    mask, ref = select_targets(start, goal, [0, 1])
    assert mask.tolist() == [[0, 0, 1, 1], [0, 0, 1, 1]], "the cost looks at every object of the list"
    assert ref.tolist() == [[0, 1], [1, 0]], (
        "the contact reference is one-hot: the listed object farthest from its goal"
    )
    assert select_targets(start, goal, "most_changed", scored=[0])[1].tolist() == [[1, 0], [1, 0]], (
        "only scored objects"
    )
    with pytest.raises(ValueError, match="object indices in 0..1"):
        select_targets(start, goal, 2)
    with pytest.raises(ValueError, match="'all', 'most_changed'"):
        select_targets(start, goal, "biggest")


def test_keypoint_seeds_cover_the_workspace_and_lead_the_end_effector_to_their_keypoints():
    torch.manual_seed(0)
    low, high = torch.tensor(WORKSPACE[0]), torch.tensor(WORKSPACE[1])
    points = latin_hypercube(10, low, high)
    assert ((points >= low) & (points <= high)).all()
    strata = ((points - low) / (high - low) * 10).floor()  # one point per tenth of every axis
    assert all(sorted(strata[:, axis].tolist()) == list(range(10)) for axis in range(3))
    encoder = ActionEncoder(ActionEncoderConfig(hidden=32, depth=1, heads=2))
    seeds = KeypointSeeds(encoder, num_seeds=10, horizon=3, gap=30)
    ee = torch.tensor([[0.4, 0.0, 0.2], [0.3, 0.1, 0.25]])
    torch.manual_seed(1)
    chunks = seeds.raw_chunks(ee)  # (2, 10, 3, 30, 5)
    torch.manual_seed(1)
    keypoints = latin_hypercube(10, low, high, (2,))
    reached = ee[:, None] + chunks[..., :3].sum((2, 3)) * TRANSLATION_PER_UNIT
    assert torch.allclose(reached, keypoints, atol=1e-5)
    assert set(chunks[..., 4].unique().tolist()) <= {-1.0, 1.0} and chunks[..., 3].abs().max() <= 1
    assert seeds(ee).shape == (2, 10, 3, 32)


def test_play_seeds_are_real_sequences_and_keypoint_seeds_take_real_yaw_and_gripper():
    from worlddp.planning.seeds import PlaySeeds

    encoder = ActionEncoder(ActionEncoderConfig(hidden=32, depth=1, heads=2))
    sequences = torch.rand(7, 3, 4, 5) * 2 - 1  # K real sequences of T = 3 chunks of 4 steps
    seeds = PlaySeeds(encoder, sequences, num_seeds=16)
    ee = torch.zeros(2, 3)
    torch.manual_seed(0)
    raw = seeds.raw_chunks(ee)  # (2, 16, 3, 4, 5)
    torch.manual_seed(0)
    latents = seeds(ee)  # (2, 16, 3, 32): the same draw
    assert raw.shape == (2, 16, 3, 4, 5) and latents.shape == (2, 16, 3, 32)
    drawn = (raw[0, 0][None] == sequences).flatten(1).all(-1)
    assert drawn.any(), "every seed is one of the real sequences"
    with torch.no_grad():
        expected = encoder(raw[0, 0], torch.full((3,), 4))
    assert torch.allclose(latents[0, 0], expected, atol=1e-5)
    reference = torch.rand(5, 30, 5) * 0.4
    chunks = KeypointSeeds(encoder, num_seeds=4, horizon=3, gap=30, reference=reference).raw_chunks(ee)
    legs = chunks[..., 3:].reshape(-1, 30, 2)  # every leg's yaw and gripper columns
    assert (legs[:, None] == reference[None, :, :, 3:]).all(-1).all(-1).any(-1).all(), (
        "each leg's are those of a real chunk"
    )


def test_nearby_play_seeds_are_the_sequences_that_started_nearest_the_current_state():
    from worlddp.planning.seeds import PlaySeeds

    encoder = ActionEncoder(ActionEncoderConfig(hidden=32, depth=1, heads=2))
    sequences = torch.rand(6, 3, 4, 5) * 2 - 1
    starts = torch.arange(6.0)[:, None, None].expand(6, 2, 3)  # (K, N, d): sequence k started at k everywhere
    seeds = PlaySeeds(encoder, sequences, num_seeds=2, starts=starts)
    states = torch.stack([torch.full((2, 3), 4.2), torch.full((2, 3), 0.4)])  # (B=2, N, d)
    raw = seeds.raw_chunks(torch.zeros(2, 3), states)  # (2, 2, 3, 4, 5)
    assert torch.equal(raw[0], sequences[[4, 5]]) and torch.equal(raw[1], sequences[[0, 1]])
    assert torch.equal(seeds(torch.zeros(2, 3), states), seeds.latents[torch.tensor([[4, 5], [0, 1]])])
    with pytest.raises(ValueError, match="call seeds\\(ee_pos, states\\)"):
        seeds(torch.zeros(2, 3))
    with pytest.raises(ValueError, match="one start per sequence"):
        PlaySeeds(encoder, sequences, num_seeds=2, starts=starts[:5])
    assert PlannerConfig(seeds="nearby").seeds == "nearby"


def test_real_latents_make_every_plan_of_latents_that_real_chunks_produce():
    from worlddp.planning.prior import LatentPrior

    torch.manual_seed(0)
    real = torch.randn(64, 4)  # the latents of 64 real chunks
    prior = LatentPrior(real.mean(0), real.std(0), real.min(0).values, real.max(0).values, real)
    env = LatentEnv(ToyDynamics(4, 4, lambda a: 0.5 * a), num_objects=1, latent_dim=4, action_prior=prior)

    def made_of_real(plan: torch.Tensor) -> bool:  # (T, A)
        return bool((plan[:, None] == real).all(-1).any(-1).all())

    for planner in (
        ParticleFilterPlanner(env, 3, 5, 64, 4, real_latents=True),
        CEMPlanner(env, 3, 5, 64, 4, real_latents=True),
    ):
        assert made_of_real(planner(toy_start(GOAL))[PLAN]), type(planner).__name__
    assert not made_of_real(ParticleFilterPlanner(env, 3, 5, 64, 4)(toy_start(GOAL))[PLAN])
    assert make_planner(PlannerConfig(real_latents=True), env).real_latents
    with pytest.raises(ValueError, match="no latent prior"):
        ParticleFilterPlanner(linear_env(), 3, 1, 8, 2, real_latents=True)


def test_planner_config_checks_and_seed_shape_errors():
    with pytest.raises(ValueError, match="not one of"):
        PlannerConfig(name="gd")
    with pytest.raises(ValueError, match="top_k=700"):
        PlannerConfig(top_k=700)
    start = toy_start(GOAL).set("init_means", torch.zeros(10, 2, 4))
    with pytest.raises(ValueError, match="T=3"):
        ParticleFilterPlanner(linear_env(), 3, 1, 16, 4)(start)


def test_plan_recipe_swaps_the_planner_by_config(tiny_runs, tmp_path):
    import json

    from .conftest import run_script

    result = run_script(  # one Hydra multirun over the three planners
        "recipes/plan.py",
        "-m",
        f"dynamics_run={tiny_runs.dynamics}",
        f"contact_run={tiny_runs.contact}",
        "planner=pf,cem,mppi",
        "planner.num_candidates=16",
        "planner.optim_steps=2",
        "planner.gap=2",
        "offset=6",
        f"hydra.sweep.dir={tmp_path}",
        "hydra.sweep.subdir=${planner.name}",
    )
    assert result.returncode == 0, result.stderr[-3000:]
    for name in ("pf", "cem", "mppi"):
        metrics = json.loads((tmp_path / name / "plan.json").read_text())
        assert metrics["planner"] == name and metrics["num_candidates"] == 16 and metrics["planning_horizon"] == 3
        assert metrics["plan_seconds"] > 0 and metrics["plan_cost"] == metrics["plan_cost"]  # timed, not nan
        distance = metrics["plan_latent_distance_ratio"]
        assert 0 <= distance < float("inf"), "how far the plan's latents lie from real play chunks' latents"
        assert (tmp_path / name / "plan.png").stat().st_size > 1000
    wrong = run_script(
        "recipes/plan.py", f"dynamics_run={tiny_runs.dynamics}", "task=cube-triple", f"hydra.run.dir={tmp_path / 'x'}"
    )
    assert wrong.returncode != 0 and "pass task=cube-single" in wrong.stderr
