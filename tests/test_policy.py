"""The goal-conditioned diffusion policy: model, schedule, normaliser, checkpoints, the chunk executor
under TorchRL rollouts and collectors, and the DP baseline recipe."""

from __future__ import annotations

import json

import pytest
import torch
import torch.nn as nn
from omegaconf import OmegaConf

from worlddp.modules.diffusion import (
    DiffusionPolicy,
    DiffusionPolicyConfig,
    NoiseSchedule,
    Normalizer,
)

from .conftest import run_script


def tiny_policy(num_slots=3, slot_dim=8, horizon=8) -> DiffusionPolicy:
    return DiffusionPolicy(
        DiffusionPolicyConfig(num_slots=num_slots, slot_dim=slot_dim, horizon=horizon, hidden=32, depth=2, heads=4)
    )


@pytest.mark.parametrize("num_slots, slot_dim", [(3, 64), (5, 128), (7, 1024)])
def test_shapes_for_the_three_task_slot_sizes(num_slots, slot_dim):
    policy = tiny_policy(num_slots, slot_dim, horizon=40)
    context = torch.randn(2, 2 * num_slots * slot_dim + 6)
    assert policy.cfg.context_dim == context.shape[1]
    assert policy.net(torch.randn(2, 40, 5), torch.tensor([0, 99]), context).shape == (2, 40, 5)
    assert policy.eval().sample(context, steps=2).shape == (2, 40, 5)
    assert policy.loss(context, torch.rand(2, 40, 5) * 2 - 1).dim() == 0


class OracleNoise(nn.Module):
    """Predicts exactly the noise that separates its input from a known clean sample."""

    def __init__(self, clean: torch.Tensor, schedule: NoiseSchedule):
        super().__init__()
        self.clean, self.schedule = clean, schedule

    def forward(self, noisy, t, context):
        a = self.schedule.alphas_cumprod[t].reshape(-1, 1, 1)
        return (noisy - a.sqrt() * self.clean) / (1 - a).sqrt()


@pytest.mark.parametrize("steps", [1, 10])
def test_ddim_with_the_true_noise_returns_the_clean_sample(steps):
    policy = tiny_policy().eval()
    clean = torch.rand(3, 8, 5) * 1.6 - 0.8
    policy.ema = OracleNoise(clean, policy.schedule)
    sampled = policy.sample(torch.zeros(3, policy.cfg.context_dim), steps=steps)
    assert torch.allclose(sampled, clean, atol=5e-4)  # float32: at t=99 sqrt(alpha_bar) is ~5e-4
    assert policy.schedule.timesteps(1) == [99] and policy.schedule.timesteps(10)[-1] == 0
    with pytest.raises(ValueError, match="1..100"):
        policy.schedule.timesteps(101)


def test_normaliser_round_trips_and_maps_the_training_range_to_minus_one_one():
    norm = Normalizer(context_dim=4)
    actions = torch.randn(100, 5) * torch.tensor([0.1, 0.5, 1.0, 0.2, 1.0])
    actions[:, 4] = 1.0  # a constant dimension keeps the default range
    contexts = torch.randn(100, 4) * 3 + 1
    norm.fit(actions, contexts)
    scaled = norm.actions(actions)
    assert torch.allclose(scaled[:, :4].amin(0), -torch.ones(4)) and torch.allclose(
        scaled[:, :4].amax(0), torch.ones(4)
    )
    assert torch.allclose(norm.unactions(scaled), actions, atol=1e-6)
    assert torch.allclose(norm.context(contexts).mean(0), torch.zeros(4), atol=1e-5)


def test_a_checkpoint_reloads_to_identical_samples_for_the_same_seed(tmp_path):
    policy = tiny_policy()
    policy.normalizer.fit(torch.rand(50, 5), torch.randn(50, policy.cfg.context_dim))
    for _ in range(3):  # EMA away from the live weights
        for p in policy.net.parameters():
            p.data.add_(0.1 * torch.randn_like(p))
        policy.update_ema()
    torch.save(policy.state_dict(), tmp_path / "policy.pt")
    reloaded = tiny_policy()
    reloaded.load_state_dict(torch.load(tmp_path / "policy.pt"))
    context = torch.randn(4, policy.cfg.context_dim)
    first = policy.eval().sample(context, generator=torch.Generator().manual_seed(3))
    again = reloaded.eval().sample(context, generator=torch.Generator().manual_seed(3))
    assert torch.equal(first, again)
    assert not torch.equal(first, policy.train().sample(context, generator=torch.Generator().manual_seed(3))), (
        "eval samples with the EMA"
    )


def test_executor_plays_chunks_under_rollout_and_a_collector(tiny_runs):
    from torchrl.collectors import Collector

    from worlddp.envs import make_env
    from worlddp.policy import ChunkExecutor
    from worlddp.policy.keys import STEP
    from worlddp.runs.loaders import load_trained_policy

    trained = load_trained_policy(tiny_runs.policy)
    assert (trained.image_size, trained.look, trained.policy.cfg.horizon) == (32, "fast", 8)
    executor = ChunkExecutor(trained.policy, trained.encoder, replan_every=3)

    def make():
        env = make_env("cube-single", image_size=32, look="fast", seed=0, budget=7, render_masks=False)
        env.append_transform(executor.primer())
        return env

    env = make()
    rollout = env.rollout(7, executor)
    assert rollout[STEP].flatten().tolist() == [1, 2, 3, 1, 2, 3, 1]
    assert rollout["action"].abs().max() <= 1
    collector = Collector(make, executor, frames_per_batch=10, total_frames=20)
    batches = list(collector)
    collector.shutdown()
    steps = torch.cat([b[STEP].flatten() for b in batches]).tolist()
    assert steps[:10] == [1, 2, 3, 1, 2, 3, 1, 1, 2, 3], "the state restarts with each episode (budget 7)"
    with pytest.raises(ValueError, match="replan_every=9"):
        ChunkExecutor(trained.policy, trained.encoder, replan_every=9)


def test_policy_training_reports_chunk_errors_and_the_dp_recipe_evaluates(tiny_runs, tmp_path):
    metrics = json.loads((tiny_runs.policy / "metrics.json").read_text())
    assert metrics["horizon"] == 8 and {"chunk_mse", "zero_mse", "mean_mse", "ratio_to_zero", "ratio_to_mean"} <= set(
        metrics
    )
    result = run_script(
        "recipes/evaluate.py",
        "method=dp",
        f"policy_run={tiny_runs.policy}",
        "suite=layout",
        "episodes=2",
        "budget=5",
        f"hydra.run.dir={tmp_path / 'eval'}",
    )
    assert result.returncode == 0, result.stderr[-3000:]
    out = json.loads((tmp_path / "eval" / "metrics.json").read_text())
    assert out["episodes"] == 2 and [r["steps"] for r in out["per_episode"]] == [5, 5]
    assert [r["episode"] for r in out["per_episode"]] == [0, 1]
    assert "| success |" in (tmp_path / "eval" / "results.md").read_text()


def _train_tiny_policy(tiny_runs, run_dir, *overrides: str) -> None:
    """A two-step stage=policy run of the tiny runs' shape on their slot cache."""
    result = run_script(
        "recipes/train.py",
        "stage=policy",
        f"data={tiny_runs.data}",
        f"slots={tiny_runs.slots}",
        "batch_size=4",
        "train.steps=2",
        "train.eval_every=2",
        "policy.horizon=8",
        "policy.hidden=32",
        "policy.depth=1",
        *overrides,
        f"hydra.run.dir={run_dir}",
    )
    assert result.returncode == 0, result.stderr[-2000:]


def test_imagined_goals_are_the_world_models_predictions_from_the_real_chunk(tiny_runs, tmp_path):
    from worlddp.data import keys as dk
    from worlddp.data.dataset import PlayData
    from worlddp.data.slots import open_slots, run_slot_card
    from worlddp.modules.oce import SLOTS
    from worlddp.runs.builders import build_world_model
    from worlddp.runs.reading import load_run, run_config
    from worlddp.train.policy_stage import ImaginedGoals

    card = run_slot_card(run_config(tiny_runs.dynamics))
    _, model = load_run(tiny_runs.dynamics, lambda c: build_world_model(c, card), "dynamics")
    data = PlayData(tiny_runs.data)
    data.join(open_slots(tiny_runs.data, tiny_runs.slots))
    pairs = data.policy_pairs(6, split="all", horizon=8).sample()
    real = pairs["goal"][SLOTS].clone()
    imagined = ImaginedGoals(model, fraction=1.0)(pairs.clone())["goal"][SLOTS]
    with torch.no_grad():
        latents = model.encoder(pairs[dk.ACTION_CHUNK], pairs[dk.GOAL_OFFSET])
        expected = model.dynamics.rollout(
            pairs[SLOTS][:, None], latents[:, None], pairs[dk.GOAL_OFFSET][:, None].float()
        )[:, 0]
    assert torch.allclose(imagined, expected) and not torch.allclose(imagined, real)
    _train_tiny_policy(tiny_runs, tmp_path / "dp", f"policy.imagined_goals={tiny_runs.dynamics}")
    assert json.loads((tmp_path / "dp" / "metrics.json").read_text())["imagined_goals"] == str(tiny_runs.dynamics)


def test_a_policy_starts_from_another_runs_weights_only_on_its_slot_cache_and_shape(tiny_runs, tmp_path):
    from worlddp.data.slots import run_slot_card
    from worlddp.runs.builders import build_policy
    from worlddp.runs.reading import load_run, run_config
    from worlddp.train.policy_stage import start_from

    cfg = run_config(tiny_runs.policy)
    card = run_slot_card(cfg)
    _, trained = load_run(tiny_runs.policy, lambda c: build_policy(c, card), "policy")
    fresh = build_policy(cfg, card)
    assert not start_from(cfg, card, fresh), "no init_from: a fresh policy"
    cfg.policy.init_from = str(tiny_runs.policy)
    assert start_from(cfg, card, fresh)
    for name, value in trained.state_dict().items():
        assert torch.equal(fresh.state_dict()[name], value), f"{name} (the EMA weights and normaliser included)"
    with pytest.raises(ValueError, match="give the same policy"):
        start_from(cfg, card, build_policy(OmegaConf.merge(cfg, {"policy": {"hidden": 64}}), card))
    with pytest.raises(ValueError, match="give a stage=policy run of the same slot cache"):
        start_from(OmegaConf.merge(cfg, {"slots": "another"}), card, fresh)
    _train_tiny_policy(tiny_runs, tmp_path / "more", f"policy.init_from={tiny_runs.policy}")
    assert json.loads((tmp_path / "more" / "metrics.json").read_text())["init_from"] == str(tiny_runs.policy)


def test_contact_focus_names_the_tasks_objects_and_trains_on_pairs_straddling_contacts(tiny_runs, tmp_path):
    import shutil

    from tensordict import TensorDict

    from worlddp.data.dataset import PlayData
    from worlddp.envs import keys
    from worlddp.runs.reading import run_config
    from worlddp.train.policy_stage import contact_focus

    cfg = run_config(tiny_runs.policy)
    assert contact_focus(cfg, PlayData(tiny_runs.data)) is None, "no contact_focus: uniform pairs only"
    with pytest.raises(ValueError, match=r"\['drawer'\] not among cube-single's objects"):
        contact_focus(OmegaConf.merge(cfg, {"policy": {"contact_focus": ["drawer"]}}), PlayData(tiny_runs.data))
    with pytest.raises(ValueError, match="never touches them"):
        contact_focus(OmegaConf.merge(cfg, {"policy": {"contact_focus": ["cube"]}}), PlayData(tiny_runs.data))
    # the tiny play never touches its cube: a copy whose cube is touched at steps 5 and 6 of episode slot 1
    touched = tmp_path / "touched"
    shutil.copytree(tiny_runs.data, touched)
    contact = TensorDict.load_memmap(touched / "states").get(keys.CONTACT)
    contact[12 + 5 : 12 + 7] = True
    rows = contact_focus(OmegaConf.merge(cfg, {"policy": {"contact_focus": ["cube"]}}), PlayData(touched))
    assert rows.tolist() == [17, 18]
    _train_tiny_policy(tiny_runs, tmp_path / "focus", f"data={touched}", "policy.contact_focus=[cube]")
    metrics = json.loads((tmp_path / "focus" / "metrics.json").read_text())
    assert metrics["contact_focus"] == ["cube"] and metrics["contact_focus_fraction"] == 0.5
    assert "focus_ratio_to_zero" in json.dumps(metrics), "validation on pairs straddling a contact"
