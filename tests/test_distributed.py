"""Data-parallel training under torchrun (gloo on CPU): two ranks end where one process with the same
global batch ends, and a killed two-rank run resumes from its checkpoint to where an uninterrupted one ends."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest
import torch

from .conftest import ROOT, run_script

TINY_DYNAMICS = [
    "stage=dynamics",
    "batch_size=4",
    "dynamics.depth=1",
    "dynamics.window=12",
    "action_encoder.hidden=32",
    "action_encoder.depth=1",
    "action_encoder.heads=2",
    "train.eval_every=0",
    "train.log_every=1",
    "threads=1",
    "logger.backend=none",
]


def _torchrun(*args: str) -> list[str]:
    return [
        sys.executable,
        "-m",
        "torch.distributed.run",
        "--standalone",
        "--nnodes=1",
        "--nproc_per_node=2",
        "recipes/train.py",
        *args,
    ]


def _weights(run) -> dict:
    return torch.load(run / "last.pt", map_location="cpu", weights_only=False)["model"]


def _assert_same(a: dict, b: dict, atol: float = 1e-5) -> None:
    assert a.keys() == b.keys()
    for name in a:
        assert torch.allclose(a[name], b[name], atol=atol), name


def test_two_ddp_ranks_train_like_one_process_with_the_same_global_batch(tiny_runs, tmp_path):
    args = [f"data={tiny_runs.data}", f"slots={tiny_runs.slots}", *TINY_DYNAMICS, "train.steps=5"]
    single = run_script("recipes/train.py", *args, f"hydra.run.dir={tmp_path / 'one'}")
    assert single.returncode == 0, single.stderr[-3000:]
    ddp = subprocess.run(
        _torchrun(*args, f"hydra.run.dir={tmp_path / 'two'}"), cwd=ROOT, capture_output=True, text=True, timeout=300
    )
    assert ddp.returncode == 0, ddp.stderr[-3000:]
    one, two = _weights(tmp_path / "one"), _weights(tmp_path / "two")
    _assert_same(one, two)
    assert not torch.equal(one["dynamics.final.weight"], torch.zeros_like(one["dynamics.final.weight"])), "it trained"
    assert not (tmp_path / "two" / "scalars").exists()  # rank 0 alone logs (here: no logger at all)


def test_a_killed_ddp_run_resumes_to_where_an_uninterrupted_run_ends(tiny_runs, tmp_path):
    steps = 60  # checkpoints every 10: killed after the first, resumed for the rest
    args = [
        f"data={tiny_runs.data}",
        f"slots={tiny_runs.slots}",
        *TINY_DYNAMICS,
        f"train.steps={steps}",
        "train.ckpt_every=10",
    ]
    run = tmp_path / "ddp"
    process = subprocess.Popen(
        _torchrun(*args, f"hydra.run.dir={run}"),
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        start_new_session=True,
    )
    deadline = time.time() + 180
    while not (run / "last.pt").exists() and time.time() < deadline and process.poll() is None:
        time.sleep(0.05)
    os.killpg(process.pid, signal.SIGKILL)
    process.wait()
    assert process.returncode == -signal.SIGKILL, "killed mid-run"
    killed_at = torch.load(run / "last.pt", map_location="cpu", weights_only=False)["step"]
    assert 0 < killed_at < steps
    resumed = subprocess.run(
        _torchrun(*args, "resume=true", f"hydra.run.dir={run}"), cwd=ROOT, capture_output=True, text=True, timeout=300
    )
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    whole = subprocess.run(
        _torchrun(*args, f"hydra.run.dir={tmp_path / 'whole'}"), cwd=ROOT, capture_output=True, text=True, timeout=300
    )
    assert whole.returncode == 0, whole.stderr[-3000:]
    assert torch.load(run / "last.pt", map_location="cpu", weights_only=False)["step"] == steps
    _assert_same(_weights(run), _weights(tmp_path / "whole"), atol=1e-7)


def test_bf16_autocast_trains_and_compile_flags_keep_models_picklable(tiny_runs, tmp_path):
    import pickle

    from worlddp.modules.diffusion import DiffusionPolicy, DiffusionPolicyConfig
    from worlddp.modules.dynamics import CDiT, CDiTConfig
    from worlddp.planning.latent_env import _DynamicsStep

    args = [f"data={tiny_runs.data}", f"slots={tiny_runs.slots}", *TINY_DYNAMICS, "train.steps=3", "train.bf16=true"]
    result = run_script("recipes/train.py", *args, f"hydra.run.dir={tmp_path / 'bf16'}")
    assert result.returncode == 0, result.stderr[-3000:]
    assert all(v.dtype != torch.bfloat16 for v in _weights(tmp_path / "bf16").values()), "parameters stay float32"
    policy = DiffusionPolicy(DiffusionPolicyConfig(horizon=4, hidden=16, depth=1, heads=2)).compile_denoiser()
    step = _DynamicsStep(CDiT(CDiTConfig(depth=1, heads=2)), 30.0, compile=True)
    for model in (policy, step):
        assert pickle.loads(pickle.dumps(model)) is not None  # compiled lazily, in the process that runs it


def test_a_missing_gpu_is_refused_with_the_fix_and_bf16_planning_keeps_float32_states():
    from worlddp.modules.dynamics import CDiT, CDiTConfig
    from worlddp.planning.latent_env import _DynamicsStep
    from worlddp.train.distributed import DistributedContext, training_device

    with pytest.raises(ValueError, match="not one of cpu, cuda"):
        training_device("gpu", DistributedContext())
    if not torch.cuda.is_available():
        with pytest.raises(RuntimeError, match="train.device=cpu"):
            training_device("cuda", DistributedContext())
    torch.manual_seed(0)
    cdit = CDiT(CDiTConfig(depth=1, heads=2))
    for p in cdit.parameters():  # off the adaLN-zero start, where a step is the identity
        p.data.normal_(0.0, 0.2)
    history, action = torch.randn(6, 1, cdit.cfg.num_slots, cdit.cfg.slot_dim), torch.randn(6, cdit.cfg.latent_dim)
    full = _DynamicsStep(cdit, 30.0)(history, action)
    half = _DynamicsStep(cdit, 30.0, bf16=True)(history, action)
    assert half.dtype == torch.float32
    assert not torch.equal(half, full), "the step ran in bfloat16"
    assert (half - full).abs().max() < 0.05 * full.abs().max()
