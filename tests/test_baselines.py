"""The paper's baselines and ablations (issue 10): their pieces, and every row of the table built from
config and run for one episode on the micro pipeline's tiny models."""

from __future__ import annotations

import json

import pytest
import torch

from worlddp.data.samplers import DynamicsWindowSampler
from worlddp.modules.dynamics import (
    ActionEncoder,
    ActionEncoderConfig,
    CDiT,
    CDiTConfig,
)
from worlddp.modules.lewm import sigreg
from worlddp.modules.state_encoders import pool_patches
from worlddp.planning import CEMPlanner, select_targets
from worlddp.planning.latent_env import LatentEnv
from worlddp.policy.mpc import CHUNKS, RecedingChunkMPC

from .conftest import run_script

ROWS = [
    "worlddp",
    "wo_pf",
    "wo_cp",
    "image_cost",
    "wo_oce",
    "wo_dp",
    "worlddp_dp100",
    "dp40",
    "dp100",
    "hecrl",
    "dinowm",
    "lewm",
]


def test_sigreg_scores_gaussian_embeddings_below_collapsed_and_stretched_ones():
    torch.manual_seed(0)
    gaussian = torch.randn(512, 16)
    scores = {
        "gaussian": sigreg(gaussian, 64, 17),
        "collapsed": sigreg(0.01 * gaussian + 1.0, 64, 17),
        "stretched": sigreg(5 * gaussian, 64, 17),
        "one axis": sigreg(gaussian * torch.tensor([10.0] + [0.1] * 15), 64, 17),
    }
    assert all(scores["gaussian"] < 0.2 * value for name, value in scores.items() if name != "gaussian"), scores


def test_strided_windows_are_exactly_stride_apart_inside_one_episode():
    sampler = DynamicsWindowSampler(torch.tensor([0, 3]), episode_len=50, n_frames=4, window=100, stride=12)
    sampler._rng = torch.Generator().manual_seed(0)
    rows, _ = sampler.sample(None, 4 * 64)
    rows = rows.reshape(64, 4)
    assert (rows.diff(dim=1) == 12).all()
    assert ((rows // 50) == (rows[:, :1] // 50)).all() and set((rows[:, 0] // 50).tolist()) == {0, 3}
    with pytest.raises(ValueError, match="stride=20"):
        DynamicsWindowSampler(torch.tensor([0]), episode_len=50, n_frames=4, stride=20)


def test_patch_pooling_averages_grid_blocks():
    features = torch.arange(16.0).reshape(1, 16, 1)  # a 4 x 4 grid, value = index
    pooled = pool_patches(features, 2)
    assert pooled.flatten().tolist() == [2.5, 4.5, 10.5, 12.5]
    with pytest.raises(ValueError, match="pool a 16-patch grid by 3"):
        pool_patches(features, 3)


def test_the_image_target_covers_every_token_and_patch_states_refuse_object_targets():
    slots, goal = torch.randn(5, 8), torch.randn(5, 8)
    mask, ref = select_targets(slots, goal, "image")
    assert mask.tolist() == [1.0] * 5 and ref.tolist() == [1.0] * 3
    mask, ref = select_targets(torch.randn(16, 4), torch.randn(16, 4), "image", num_objects=1)
    assert mask.sum() == 16 and ref.tolist() == [1.0]
    with pytest.raises(ValueError, match="use target 'image'"):
        select_targets(torch.randn(16, 4), torch.randn(16, 4), "all", num_objects=1)


class _FirstToken(torch.nn.Module):
    """A stand-in state encoder: the mean colour of the image as one 4-d token."""

    slot_shape = (1, 4)

    def forward(self, pixels):
        return torch.cat([pixels.float().mean((-1, -2)), torch.zeros(*pixels.shape[:-3], 1)], -1)[..., None, :] / 255


def test_receding_chunk_mpc_plays_its_budget_of_chunks_then_holds_still():
    from worlddp.envs import make_env

    torch.manual_seed(0)
    encoder = ActionEncoder(ActionEncoderConfig(hidden=16, depth=1, heads=2, latent_dim=8))
    dynamics = CDiT(CDiTConfig(num_slots=1, slot_dim=4, latent_dim=8, depth=1, heads=1, max_context=1))
    env = LatentEnv(dynamics, num_objects=1, gap=5, latent_dim=8, action_encoder=encoder, object_tokens=False)
    assert env.action_spec.shape == (25,)
    planner = CEMPlanner(env, planning_horizon=3, optim_steps=2, num_candidates=8, top_k=2)
    policy = RecedingChunkMPC(planner, _FirstToken(), target="image", execute=2, budget=3, num_objects=1)
    task_env = make_env("cube-single", image_size=32, look="fast", seed=0, budget=30, render_masks=False)
    task_env.append_transform(policy.primer())
    rollout = task_env.rollout(30, policy, break_when_any_done=False)
    planned = (rollout["hl", "plan_seconds"].squeeze(-1) > 0).nonzero().squeeze(-1).tolist()
    assert planned == [0, 10], "plans at the start and after 2 chunks of 5 steps; the budget (3) allows one chunk more"
    assert rollout[CHUNKS][-1].item() == 3
    actions = rollout["action"]
    assert actions[:15].abs().sum(-1).gt(0).all() and actions[15:].abs().sum().item() == 0.0  # then it holds still
    assert planner.planning_horizon == 3, "the shrunken horizon of the last plan is restored"


@pytest.fixture(scope="module")
def micro_table(micro_pipeline):
    """The micro pipeline's directory after the baseline and ablation training stages of micro-table."""
    root, first = micro_pipeline
    assert first.returncode == 0, first.stderr[-3000:]
    result = run_script(
        "recipes/pipeline.py",
        "experiment=micro-table",
        "experiment.table.rows=[]",
        "launch=forkserver",
        f"hydra.run.dir={root}",
        timeout=600,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    assert result.stdout.count("skipped") == 12 and "[19/19] lewm: done" in result.stdout
    return root


@pytest.mark.parametrize("row", ROWS)
def test_every_row_builds_from_config_and_completes_one_episode(micro_table, row, tmp_path):
    from worlddp.eval.harness import evaluate_method
    from worlddp.eval.methods import METHODS, episode_suite
    from worlddp.eval.report import method_label
    from worlddp.pipeline.dry_run import composed

    small = [
        "planner.num_candidates=8",
        "planner.top_k=2",
        "planner.optim_steps=1",
        "planner.gap=3",
        "steps_per_subgoal=4",
    ]
    if row in ("dinowm", "lewm"):  # 4 chunks of 2 steps: inside the micro world models' 12-step windows
        small = [
            "method.planner.num_candidates=8",
            "method.planner.top_k=2",
            "method.planner.optim_steps=1",
            "method.chunk=2",
        ]
    cfg = composed("evaluate", [f"row={row}", f"runs={micro_table}", "suite=layout", "episodes=1", "videos=0", *small])
    method = METHODS[cfg.method.name](cfg)
    metrics = evaluate_method(method, episode_suite(cfg, cfg.task), 10, tmp_path, workers=1, seed=0, videos=0)
    assert metrics["episodes"] == 1 and metrics["per_episode"][0]["steps"] == 10
    assert method_label(metrics) == cfg.label
    if cfg.method.name != "dp":
        assert metrics["plans"] >= 1


def test_a_multirun_over_rows_lands_in_one_table(micro_table, tmp_path):
    sweep = tmp_path / "sweep"
    result = run_script(
        "recipes/evaluate.py",
        "-m",
        "row=dinowm,wo_cp",
        f"runs={micro_table}",
        "episodes=1",
        "budget=6",
        "videos=0",
        "++method.planner.num_candidates=8",
        "++method.planner.top_k=2",
        "++method.planner.optim_steps=1",
        "++method.chunk=2",
        "planner.num_candidates=8",
        "planner.top_k=2",
        "planner.optim_steps=1",
        "planner.gap=3",
        "steps_per_subgoal=3",
        "suite=layout",
        f"hydra.sweep.dir={sweep}",
    )
    assert result.returncode == 0, result.stderr[-3000:]
    labels = {json.loads(p.read_text())["label"] for p in sweep.rglob("metrics.json")}
    assert labels == {"DINO-WM", "WorldDP w/o CP"}
    table = run_script("recipes/report.py", f"runs=[{sweep}]", f"hydra.run.dir={tmp_path / 'report'}")
    assert table.returncode == 0, table.stderr[-3000:]
    text = (tmp_path / "report" / "report.md").read_text()
    assert text.index("DINO-WM") < text.index("WorldDP w/o CP"), "rows in the paper's order"


def test_the_success_chart_draws_a_bar_for_every_row_of_the_full_table():
    from worlddp.figures import bar_chart

    picture = bar_chart("success", [f"row {i}" for i in range(len(ROWS))], [i / len(ROWS) for i in range(len(ROWS))])
    assert picture.size[1] > 12 * 10
