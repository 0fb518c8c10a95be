"""Episode by episode, two or more evaluations of the same suite and seeds: success, success apart for the
episodes that start with the gripper touching an object and for the others, the episodes each run gains and
loses against the first, with the two-sided sign test of that difference, and a picture of chosen episodes'
distance to the goal per step (``distance_curve``).

    python benchmarks/compare_runs.py RUN_A RUN_B [RUN_C ...] [--labels A B C] [--episodes 7,12] \
        [--start-from RUN] [--out compare.png]

Each RUN is an evaluation directory of recipes/evaluate.py (its metrics.json). Runs written before the
``start_contact`` diagnostic existed take it from ``--start-from``, a run of the same suite that has it.
"""

from __future__ import annotations

import argparse
import json
from math import comb
from pathlib import Path

from PIL import Image
from timing import print_table

from worlddp.figures import line_chart


def sign_test(gained: int, lost: int) -> float:
    """Two-sided p-value of ``gained`` against ``lost`` changed episodes under a fair coin."""
    n, k = gained + lost, min(gained, lost)
    if n == 0:
        return 1.0
    return min(1.0, 2 * sum(comb(n, i) for i in range(k + 1)) / 2**n)


def episodes(run: Path) -> dict[int, dict]:
    metrics = json.loads((run / "metrics.json").read_text())
    return {r["episode"]: r for r in metrics["per_episode"]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--labels", nargs="*", help="one per run (default: the directories' names)")
    parser.add_argument("--episodes", default="", help="comma-separated episodes to draw")
    parser.add_argument("--start-from", type=Path, help="a run of the same suite with start_contact per episode")
    parser.add_argument("--out", type=Path, default=Path("compare.png"))
    args = parser.parse_args()
    labels = args.labels or [run.name for run in args.runs]
    if len(labels) != len(args.runs):
        parser.error(f"{len(labels)} labels for {len(args.runs)} runs: give one label per run")
    records = [episodes(run) for run in args.runs]
    if any(r.keys() != records[0].keys() for r in records):
        parser.error("the runs do not hold the same episodes: compare evaluations of one suite")
    sources = [episodes(args.start_from)] if args.start_from else records
    contact = {
        e: next((s[e]["start_contact"] for s in sources if "start_contact" in s.get(e, {})), None) for e in records[0]
    }
    groups = {"in contact": [e for e, c in contact.items() if c], "free": [e for e, c in contact.items() if c is False]}
    rows = []
    for label, run in zip(labels, records):
        gained = [e for e in run if run[e]["success"] and not records[0][e]["success"]]
        lost = [e for e in run if records[0][e]["success"] and not run[e]["success"]]
        split = [
            f"{sum(run[e]['success'] for e in group)} / {len(group)}" if group else "–" for group in groups.values()
        ]
        rows.append(
            [label, f"{sum(r['success'] for r in run.values())} / {len(run)}", *split]
            + [f"{len(gained)} {gained}", f"{len(lost)} {lost}", f"{sign_test(len(gained), len(lost)):.2f}"]
        )
    print_table(
        ["run", "success", "starting in contact", "starting free", "gained vs first", "lost vs first", "sign test p"],
        rows,
    )
    chosen = [int(e) for e in args.episodes.split(",") if e]
    if chosen:
        charts = [
            line_chart(
                f"episode {e}: distance to the goal (m) per step",
                {
                    label: (list(range(1, len(run[e]["distance_curve"]) + 1)), run[e]["distance_curve"])
                    for label, run in zip(labels, records)
                },
            )
            for e in chosen
        ]
        sheet = Image.new("RGB", (sum(c.width for c in charts), max(c.height for c in charts)), "white")
        for k, chart in enumerate(charts):
            sheet.paste(chart, (sum(c.width for c in charts[:k]), 0))
        sheet.save(args.out)
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
