"""CPU smoke runs of the recipes, through their command lines as a user types them."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
from PIL import Image

from worlddp.envs import generate_suite, load_suite

ROOT = Path(__file__).resolve().parents[1]


def run_recipe(name: str, *overrides: str) -> subprocess.CompletedProcess:
    result = subprocess.run(
        [sys.executable, str(ROOT / "recipes" / f"{name}.py"), *overrides],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=ROOT,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    return result


def test_show_task_writes_a_picture_of_start_goal_and_masks(tmp_path):
    run_recipe("show_task", "task=scene-direct", "image_size=64", "look=fast", f"hydra.run.dir={tmp_path}")
    picture = np.asarray(Image.open(tmp_path / "scene-direct.png"))
    assert picture.shape[1] > 4 * 64 and picture.std() > 10, "four panels with content"
    assert (tmp_path / ".hydra" / "config.yaml").exists(), "the resolved config is kept beside the output"


def test_show_task_names_an_unknown_task(tmp_path):
    result = subprocess.run(
        [sys.executable, str(ROOT / "recipes" / "show_task.py"), "task=cube-quad", f"hydra.run.dir={tmp_path}"],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=ROOT,
    )
    assert result.returncode != 0
    assert "unknown task= 'cube-quad'; known tasks: cube-single" in result.stderr


def test_make_suite_writes_the_seeded_suite(tmp_path):
    out = tmp_path / "triple.json"
    run_recipe(
        "make_suite",
        "task=cube-triple",
        "suite=layout",
        "episodes=3",
        "seed=1000",
        f"out={out}",
        f"hydra.run.dir={tmp_path}",
    )
    written = load_suite(out, task="cube-triple")
    expected = generate_suite("cube-triple", 3, seed=1000)
    assert np.array_equal(written.episodes[2].goal.qpos, expected.episodes[2].goal.qpos)
