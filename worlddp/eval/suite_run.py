"""Run a TorchRL policy over an episode suite, one episode after another in one env, and score each
episode at its last step (the paper scores the final state)."""

from __future__ import annotations

import time

import torch
from tqdm import tqdm

from worlddp.envs import keys


def run_suite(env, policy, episodes, progress: bool = True) -> list[dict]:
    """The given episode indices of the env's suite, each from a reset into it to the env's budget
    (``StepCounter`` truncates); one record per episode."""
    records = []
    for index in tqdm(list(episodes), desc="episodes", unit="ep", disable=not progress):
        began = time.perf_counter()
        with torch.no_grad():
            start = env.reset(options={"episode": int(index)})
            rollout = env.rollout(10**9, policy, auto_reset=False, tensordict=start, break_when_any_done=True)
        last = rollout[-1]["next"]
        records.append(
            {
                "episode": int(rollout[0][keys.EPISODE_INDEX].item()),
                "success": bool(last[keys.SUCCESS].item()),
                "success_ogbench": bool(last[keys.SUCCESS_OGBENCH].item()),
                "cubes_placed": int(last[keys.CUBES_PLACED].item()),
                "steps": rollout.shape[0],
                "seconds": time.perf_counter() - began,
            }
        )
    return records


def summarise(records: list[dict]) -> dict:
    n = len(records)
    return {
        "episodes": n,
        "success": sum(r["success"] for r in records) / n,
        "success_ogbench": sum(r["success_ogbench"] for r in records) / n,
        "mean_steps": sum(r["steps"] for r in records) / n,
        "seconds_per_episode": sum(r["seconds"] for r in records) / n,
    }
