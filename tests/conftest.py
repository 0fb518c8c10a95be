"""Shared fixtures: one small env per task, and one tiny trained pipeline (play data, OCE, slots,
dynamics, contact head), each built once per session."""

from __future__ import annotations

import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import pytest
import torch

import worlddp  # noqa: F401  (MUJOCO_GL before mujoco)
from worlddp.envs import TASKS, make_env
from worlddp.pipeline.launch import RecipeForkServer

torch.set_num_threads(1)

TEST_IMAGE_SIZE = 64

# A session fixture is built once per xdist worker that uses it; the tests of each costly one share a
# group, so that ``pytest -n 2 --dist loadgroup`` (the README's command) builds it once.
SHARED_ONCE = ("micro_pipeline", "tiny_runs")


def pytest_collection_modifyitems(items) -> None:
    for item in items:
        fixture = next((name for name in SHARED_ONCE if name in item.fixturenames), None)
        if fixture is not None:
            item.add_marker(pytest.mark.xdist_group(fixture))


@pytest.fixture(scope="session", params=list(TASKS))
def task_env(request):
    """(task name, TorchRL env at 64 px, fast look, seeded)."""
    env = make_env(request.param, image_size=TEST_IMAGE_SIZE, look="fast", seed=0)
    yield request.param, env
    env.close()


ROOT = Path(__file__).resolve().parents[1]


RECIPE_SERVER = RecipeForkServer()  # its server starts with this worker's first recipe run


def run_script(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    """A recipe (or script) of the repository run as a user would, from its root: ``recipes/NAME.py ARGS``
    as ``python -m worlddp.recipes.NAME ARGS`` forked from ``RECIPE_SERVER`` (which saves the 6 s of imports
    of a fresh interpreter), any other script in a fresh interpreter."""
    script, *rest = args
    if not (script.startswith("recipes/") and script.endswith(".py")):
        return subprocess.run([sys.executable, *args], cwd=ROOT, capture_output=True, text=True, timeout=timeout)
    with tempfile.TemporaryDirectory() as streams:
        stdout, stderr = Path(streams) / "stdout", Path(streams) / "stderr"
        process = RECIPE_SERVER.start(f"worlddp.recipes.{Path(script).stem}", rest, stdout, stderr, ROOT)
        try:
            process.wait(timeout)
        except subprocess.TimeoutExpired:
            process.kill()
            raise
        return subprocess.CompletedProcess(
            [sys.executable, *args], process.returncode, stdout.read_text(), stderr.read_text()
        )


@dataclass(frozen=True)
class TinyRuns:
    data: Path  # a 2 x 12 cube-single dataset at 32 px
    slots: str  # its slot cache name
    oce: Path
    dynamics: Path
    contact: Path
    policy: Path  # an 8-step diffusion policy


@pytest.fixture(scope="session")
def tiny_runs(tmp_path_factory) -> TinyRuns:
    """Every training stage of the recipes at toy size (seconds each), in one temporary directory."""
    from worlddp.data.collect import CollectionConfig, collect
    from worlddp.data.render import render
    from worlddp.data.slots import SLOT_DIR

    tmp = tmp_path_factory.mktemp("pipeline")
    root = tmp / "ds"
    collect(root, CollectionConfig("cube-single", episodes=2, episode_len=12), progress=False)
    render(root, image_size=32, look="fast", progress=False)

    def check(result: subprocess.CompletedProcess) -> None:
        assert result.returncode == 0, result.stderr[-3000:]

    check(
        run_script("recipes/cache_features.py", f"data={root}", "rendition=32px-fast", f"hydra.run.dir={tmp / 'cache'}")
    )
    check(
        run_script(
            "recipes/train.py",
            "stage=oce",
            f"data={root}",
            "rendition=32px-fast",
            "batch_size=4",
            "train.steps=6",
            "train.ckpt_every=3",
            "train.eval_every=3",
            "train.log_every=1",
            "oce.decoder_hidden=32",
            f"hydra.run.dir={tmp / 'oce'}",
        )
    )
    check(run_script("recipes/encode.py", f"data={root}", f"run={tmp / 'oce'}", f"hydra.run.dir={tmp / 'enc'}"))
    (name,) = [p.name for p in (root / SLOT_DIR).iterdir()]
    small = ["batch_size=4", "train.steps=4", "train.eval_every=2", "train.log_every=1", "threads=1"]
    check(
        run_script(
            "recipes/train.py",
            "stage=dynamics",
            f"data={root}",
            f"slots={name}",
            *small,
            "dynamics.depth=2",
            "dynamics.window=12",
            "action_encoder.hidden=32",
            "action_encoder.depth=1",
            "action_encoder.heads=2",
            f"hydra.run.dir={tmp / 'dyn'}",
        )
    )
    check(
        run_script(
            "recipes/train.py",
            "stage=contact",
            f"data={root}",
            f"slots={name}",
            *small,
            f"hydra.run.dir={tmp / 'contact'}",
        )
    )
    check(
        run_script(
            "recipes/train.py",
            "stage=policy",
            f"data={root}",
            f"slots={name}",
            *small,
            "policy.horizon=8",
            "policy.hidden=32",
            "policy.depth=1",
            f"hydra.run.dir={tmp / 'policy'}",
        )
    )
    return TinyRuns(root, name, tmp / "oce", tmp / "dyn", tmp / "contact", tmp / "policy")


@pytest.fixture(scope="session")
def micro_pipeline(tmp_path_factory) -> tuple[Path, subprocess.CompletedProcess]:
    """(directory, result) of ``recipes/pipeline.py experiment=micro``, run once per session."""
    root = tmp_path_factory.mktemp("micro") / "run"
    return root, run_script(
        "recipes/pipeline.py", "experiment=micro", "launch=forkserver", f"hydra.run.dir={root}", timeout=600
    )
