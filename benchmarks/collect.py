"""Throughput of the play-data passes, measured side by side in one run.

    python benchmarks/collect.py [--task cube-single] [--episodes 8] [--episode-len 200]

Prints frames/s of the state pass and of the render pass (64 px, fast look) with 1 and 2 workers, the
2-worker speed-up, and the time to sample a batch of 128 dynamics windows (5 frames in 100) from a
20 000-frame dataset. Rates are steady-state: each pass runs on ``episodes`` and then on 3x as many
episodes, and the extra frames are divided by the extra time, so worker start-up cancels out.
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import tempfile
import time
from pathlib import Path

import torch
from tensordict import TensorDict

import worlddp  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from worlddp.data.collect import CollectionConfig, PlayWriter, collect
from worlddp.data.dataset import PlayData
from worlddp.data.render import render
from worlddp.data.storage import STATES


def timed(fn) -> float:
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def tiled_dataset(source: Path, root: Path, frames: int) -> None:
    """A dataset of ``frames`` rows made by repeating the episodes of ``source`` (for sampling speed only)."""
    card = PlayData(source).card
    length = card["collection"]["episode_len"]
    episodes = frames // length
    writer = PlayWriter(root, CollectionConfig(card["task"], episodes=episodes, episode_len=length))
    columns = TensorDict.load_memmap(source / STATES)
    stored = len(card["episode_ids"])
    rows = {i: columns[(i % stored) * length : (i % stored + 1) * length].clone() for i in range(episodes)}
    writer.commit(rows, list(range(episodes)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="cube-single")
    parser.add_argument("--episodes", type=int, default=4)
    parser.add_argument("--episode-len", type=int, default=200)
    args = parser.parse_args()
    torch.set_num_threads(1)
    frames = args.episodes * args.episode_len  # the small run; the big one has 3x
    work = Path(tempfile.mkdtemp(prefix="worlddp-bench-"))
    config = CollectionConfig(args.task, episodes=args.episodes, episode_len=args.episode_len)
    big = CollectionConfig(args.task, episodes=3 * args.episodes, episode_len=args.episode_len)

    def steady_rate(run_small, run_big) -> float:
        return 2 * frames / (timed(run_big) - timed(run_small))

    try:
        state, pixels = {}, {}
        for w in (1, 2):
            small_dir, big_dir = work / f"w{w}", work / f"w{w}-big"
            state[w] = steady_rate(
                lambda: collect(small_dir, config, workers=w, progress=False),
                lambda: collect(big_dir, big, workers=w, progress=False),
            )
            pixels[w] = steady_rate(
                lambda: render(small_dir, 64, "fast", workers=w, progress=False),
                lambda: render(big_dir, 64, "fast", workers=w, progress=False),
            )
        print(f"{args.task}: runs of {args.episodes} and {3 * args.episodes} episodes x {args.episode_len} steps")
        print("| pass | 1 worker frames/s | 2 workers frames/s | 2 / 1 |")
        print("|---|---|---|---|")
        print(f"| state (no rendering) | {state[1]:.0f} | {state[2]:.0f} | {state[2] / state[1]:.2f}x |")
        print(f"| render 64 px fast | {pixels[1]:.1f} | {pixels[2]:.1f} | {pixels[2] / pixels[1]:.2f}x |")
        tiled_dataset(work / "w1", work / "big", 20_000)
        buffer = PlayData(work / "big").dynamics_windows(128, split="all", n_frames=5, window=100)
        buffer.sample()
        times = [1e3 * timed(buffer.sample) for _ in range(50)]
        print(
            f"sample 128 dynamics windows (5 in 100) from 20 000 frames: {statistics.median(times):.1f} ms (median "
            "of 50)"
        )
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
