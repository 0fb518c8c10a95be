"""Bad inputs a new user gives, each refused with a message that names the input and the fix, before
anything is written or changed on disk."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch

from worlddp.data.collect import CollectionConfig
from worlddp.data.dataset import PlayData
from worlddp.envs import OGBenchTask
from worlddp.planning import PlannerConfig
from worlddp.runs.reading import read_checkpoint, run_config, same_path
from worlddp.train.trainer import TrainConfig

from .conftest import TEST_IMAGE_SIZE


def _tree(root: Path) -> dict:
    """Every file under ``root`` with its size and modification time."""
    return {p: (p.stat().st_size, p.stat().st_mtime_ns) for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def task_env():
    env = OGBenchTask("cube-single", image_size=TEST_IMAGE_SIZE, look="fast", render_masks=False)
    env.reset(seed=0)
    yield env
    env.close()


@pytest.mark.parametrize("action", [[np.nan, 0, 0, 0, 0], [0, np.inf, 0, 0, 0]])
def test_a_non_finite_action_is_refused_before_the_simulator_moves(task_env, action):
    before = task_env.sim.get_state().qpos.copy()
    with pytest.raises(ValueError, match="is not finite"):
        task_env.step(np.array(action))
    assert np.array_equal(task_env.sim.get_state().qpos, before)


def test_an_action_of_the_wrong_shape_names_the_shape_the_env_takes(task_env):
    with pytest.raises(ValueError, match=r"an action of shape \(4,\); the env takes one action of shape \(5,\)"):
        task_env.step(np.zeros(4))


def test_negative_collection_noise_is_refused_before_a_card_is_written(tmp_path):
    from worlddp.data.collect import collect

    with pytest.raises(ValueError, match="noise=-0.5 must be a finite number >= 0"):
        collect(
            tmp_path / "data", CollectionConfig("cube-single", episodes=1, episode_len=5, noise=-0.5), progress=False
        )
    assert not (tmp_path / "data").exists()


@pytest.mark.parametrize(
    ("key", "value", "message"),
    [
        ("steps", 0, "train.steps=0 must be a whole number >= 1"),
        ("lr", "fast", "train.lr='fast' must be a finite number >= 0"),
        ("lr", 0.0, "train.lr=0 would not train"),
        ("final_lr", math.nan, "train.final_lr=nan must be a finite number"),
    ],
)
def test_training_settings_are_checked_with_their_key(key, value, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        TrainConfig(**{key: value})


@pytest.mark.parametrize(
    ("values", "message"),
    [
        ({"sigma": math.nan}, "planner.sigma=nan must be a positive finite number"),
        ({"sigma": -1.0}, "planner.sigma=-1.0 must be a positive finite number"),
        ({"name": "cem", "top_k": 1}, "cem refits a std to its elites and needs top_k >= 2"),
        ({"anneal": 0.0}, r"planner.anneal=0.0 must be in \(0, 1\]"),
    ],
)
def test_planner_settings_that_would_give_nan_plans_are_refused(values, message):
    with pytest.raises(ValueError, match=message):
        PlannerConfig(**values)


def test_sampling_refuses_empty_batches_and_horizons_longer_than_the_episodes(tiny_runs):
    data = PlayData(tiny_runs.data)  # episodes of 12 steps
    before = _tree(tiny_runs.data)
    with pytest.raises(ValueError, match="batch_size=0 must be at least 1"):
        data.frames(0)
    with pytest.raises(
        ValueError, match="policy horizon=40 needs episodes longer than 40 steps.*pass policy.horizon < 12"
    ):
        data.policy_pairs(8, horizon=40)
    with pytest.raises(
        ValueError, match="dynamics window=100 steps is longer than the episodes.*pass dynamics.window <= 12"
    ):
        data.dynamics_windows(10, window=100)
    assert _tree(tiny_runs.data) == before


def test_a_run_of_the_wrong_stage_is_named_with_the_stage_it_should_be(tiny_runs):
    from worlddp.runs.loaders import load_trained_policy

    with pytest.raises(
        ValueError, match=f"{tiny_runs.oce} is a stage=oce run; pass a recipes/train.py run of stage=policy"
    ):
        load_trained_policy(tiny_runs.oce)
    with pytest.raises(ValueError, match="stage=dynamics or lewm"):
        run_config(tiny_runs.policy, ("dynamics", "lewm"))


def test_a_truncated_checkpoint_names_its_path_and_the_fix(tmp_path, tiny_runs):
    cut = tmp_path / "last.pt"
    cut.write_bytes((tiny_runs.policy / "last.pt").read_bytes()[:1000])
    with pytest.raises(ValueError, match=f"{cut} cannot be read .*delete it to train this run from the start"):
        read_checkpoint(cut)


def test_a_truncated_dataset_card_says_what_happened(tmp_path):
    from worlddp.data.storage import CARD, load_card

    (tmp_path / CARD).write_text('{"format": "worlddp-play", "task": "cube-si')
    with pytest.raises(ValueError, match="was cut short or edited"):
        load_card(tmp_path)


def test_runs_given_the_same_dataset_by_relative_and_absolute_paths_match(tiny_runs, monkeypatch):
    monkeypatch.chdir(tiny_runs.data.parent)
    assert same_path(tiny_runs.data.name, tiny_runs.data)
    assert not same_path(tiny_runs.data.name, tiny_runs.data.parent)


def test_evaluation_refuses_zero_workers(tiny_runs):
    from worlddp.envs.suites import generate_suite
    from worlddp.eval.harness import Method, run_episodes

    method = Method("dp", "cube-single", torch.nn.Identity(), None, 32, "fast")
    with pytest.raises(ValueError, match="workers=0 must be a whole number >= 1"):
        run_episodes(method, generate_suite("cube-single", 1, seed=0), budget=2, workers=0)


def test_resuming_from_a_truncated_checkpoint_fails_and_leaves_the_run_as_it_was(tiny_runs, tmp_path):
    import shutil

    from .conftest import run_script

    run = tmp_path / "policy"
    shutil.copytree(tiny_runs.policy, run)
    (run / "last.pt").write_bytes((tiny_runs.policy / "last.pt").read_bytes()[:1000])
    before = _tree(run)
    result = run_script(
        "recipes/train.py",
        "stage=policy",
        f"data={tiny_runs.data}",
        f"slots={tiny_runs.slots}",
        "batch_size=4",
        "train.steps=6",
        "policy.horizon=8",
        "policy.hidden=32",
        "policy.depth=1",
        "resume=true",
        f"hydra.run.dir={run}",
    )
    assert result.returncode != 0 and f"{run / 'last.pt'} cannot be read" in result.stderr
    after = _tree(run)
    assert {p: v for p, v in after.items() if p.suffix != ".log"} == {
        p: v for p, v in before.items() if p.suffix != ".log"
    }, "the run's config and checkpoint are untouched"
