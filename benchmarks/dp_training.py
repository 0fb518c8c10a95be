"""How fast the diffusion policy learns under a few training settings, side by side on one pipeline run's
state cache, beside how predictable its chunks are at all.

    python benchmarks/dp_training.py --run RUN [--steps 1000] [--threads 1] \
        [--setting "policy.dropout=0.3 train.lr=3e-4" --setting "policy.dropout=0.0 train.lr=3e-3" ...]

Each setting trains the run's policy stage afresh (its own ``stage.json`` command, with the setting's
overrides and ``train.steps`` last) for ``--steps`` steps into a temporary directory, one after the other,
and the table gives its steps per second and its validation ratio (the MSE of DDIM-sampled chunks to the
held-out true ones over the zero chunk's; the stage's own metric). The reference row is a deterministic
MLP regressor from the same context to the chunk, trained on the same pairs: its ratio estimates from
above the share of the chunk that the context leaves unexplained, and a sampler that matched the true
conditional distribution misses by about twice that share (a sample misses the conditional mean by as much
as the truth does): a scale for the sampled ratios, not a bound on them.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import torch
import torch.nn as nn
from omegaconf import OmegaConf
from timing import print_table

from worlddp.data import keys as dk
from worlddp.data.windows import fixed_batches
from worlddp.train.policy_stage import pair_context
from worlddp.train.world_model_stage import open_slot_data

DEFAULT_SETTINGS = [
    "policy.dropout=0.3 train.lr=3e-4",
    "policy.dropout=0.0 train.lr=3e-4",
    "policy.dropout=0.0 train.lr=3e-3",
]


def train_setting(run: Path, setting: str, steps: int, threads: int, out: Path) -> dict:
    """The policy stage of ``run`` with ``setting`` for ``steps`` steps: its metrics and steps per second."""
    command = json.loads((run / "policy" / "stage.json").read_text())["command"]
    changes = [*setting.split(), f"train.steps={steps}", f"train.eval_every={steps}", f"threads={threads}"]
    replaced = {arg.split("=", 1)[0] for arg in changes} | {"hydra.run.dir", "resume"}
    overrides = [arg for arg in command[3:] if arg.split("=", 1)[0] not in replaced] + changes  # Hydra takes a key once
    began = time.perf_counter()
    subprocess.run([sys.executable, "-m", "worlddp.recipes.train", *overrides, f"hydra.run.dir={out}"], check=True)
    seconds = time.perf_counter() - began
    return {**json.loads((out / "metrics.json").read_text()), "steps_per_s": steps / seconds}


def regressor_ratio(run: Path, steps: int, threads: int, seed: int = 0) -> float:
    """Validation MSE over the zero chunk's of an MLP trained by MSE from the policy's context to the chunk."""
    torch.set_num_threads(threads)
    torch.manual_seed(seed)
    cfg = OmegaConf.load(run / "policy" / ".hydra" / "config.yaml")
    data, _ = open_slot_data(cfg)
    horizon = cfg.policy.horizon
    train = data.policy_pairs(256, split="train", horizon=horizon)
    train.set_rng(torch.Generator().manual_seed(seed))
    val = fixed_batches(data.policy_pairs(cfg.batch_size, split=data.held_out_split, horizon=horizon), seed=1)
    contexts = torch.cat([pair_context(train.sample()) for _ in range(8)])
    mean, std = contexts.mean(0), contexts.std(0).clamp(min=1e-4)
    width = horizon * val[0][dk.ACTION_CHUNK].shape[-1]
    net = nn.Sequential(nn.Linear(len(mean), 512), nn.GELU(), nn.Linear(512, 512), nn.GELU(), nn.Linear(512, width))
    predict = lambda pairs: net((pair_context(pairs) - mean) / std).view_as(pairs[dk.ACTION_CHUNK])  # noqa: E731
    optimiser = torch.optim.AdamW(net.parameters(), 1e-3)
    for _ in range(steps):
        pairs = train.sample()
        loss = (predict(pairs) - pairs[dk.ACTION_CHUNK]).pow(2).mean()
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
    with torch.no_grad():
        error = sum((predict(p) - p[dk.ACTION_CHUNK]).pow(2).mean().item() for p in val)
        zero = sum(p[dk.ACTION_CHUNK].pow(2).mean().item() for p in val)
    return error / zero


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", type=Path, required=True, help="a pipeline directory with a policy stage")
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--setting", action="append", help="policy-stage overrides, space-separated (repeatable)")
    parser.add_argument("--regressor-steps", type=int, default=3000)
    args = parser.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for k, setting in enumerate(args.setting or DEFAULT_SETTINGS):
            result = train_setting(args.run, setting, args.steps, args.threads, Path(tmp) / str(k))
            rows.append([setting, args.steps, f"{result['steps_per_s']:.2f}", f"{result['ratio_to_zero']:.2f}"])
    unexplained = regressor_ratio(args.run, args.regressor_steps, args.threads)
    reference = f"MLP regressor (x 2: {2 * unexplained:.2f}, a matched sampler's miss if it were the mean)"
    rows.append([reference, args.regressor_steps, "–", f"{unexplained:.2f}"])
    print(f"{args.run}: cpu, {args.threads} thread(s)")
    print_table(["setting", "steps", "steps / s", "sampled chunk MSE / zero chunk's"], rows)


if __name__ == "__main__":
    main()
