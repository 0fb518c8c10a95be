"""Scene evaluations broken down by what each episode asks: which button it toggles (scene-direct), and
which way it slides the drawer or the window (opening needs the handle held, closing only a push); beside
them the button press (scene-composite) and the episodes that were at their goal at some step and not at
the end.

    python benchmarks/scene_breakdown.py EVAL_RUN [EVAL_RUN ...]

Each EVAL_RUN is a recipes/evaluate.py run of task=scene-direct or task=scene-composite (one table per
task); the slide directions of runs recorded before the diagnostics had them are read from the start and
goal states of the suite their metrics.json names.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from timing import print_table

import worlddp  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from worlddp.envs import get_task
from worlddp.envs.entities import SLIDE_JOINTS
from worlddp.envs.suites import load_suite
from worlddp.eval.harness import summarise

SLIDES = ["drawer_open", "drawer_close", "window_open", "window_close"]
SLIDE_MOVED = 0.05  # metres nearer the goal for a slide to count as moved as asked
MOVED_COLUMNS = ["slides moved as asked", "buttons toggled as asked"]
COLUMNS = {"scene-direct": ["button_0", "button_1", *SLIDES], "scene-composite": SLIDES}


def slide_addresses() -> dict[str, int]:
    """The qpos address of the drawer's and the window's slide joint in the scene."""
    simulator = get_task("scene-direct").make_simulator(image_size=64, look="fast")  # compiled, never rendered
    try:
        return {name: int(simulator.model.joint(joint).qposadr[0]) for name, joint in SLIDE_JOINTS.items()}
    finally:
        simulator.close()


def with_directions(records: list[dict], suite_path: str, task: str, address: dict[str, int]) -> list[dict]:
    """The records, each with ``drawer_opens`` and ``window_opens`` (from its suite episode where missing)."""
    suite = load_suite(suite_path, task)
    out = []
    for record in records:
        episode = suite[record["episode"]]
        start, goal = episode.start.qpos, episode.goal.qpos
        out.append(
            {
                "drawer_opens": bool(goal[address["drawer"]] < start[address["drawer"]]),  # open: -0.16 m
                "window_opens": bool(goal[address["window"]] > start[address["window"]]),  # open: 0.2 m
            }
            | record
        )
    return out


def cell(summary: dict, name: str) -> str:
    n = summary[f"episodes_{name}"]
    return "-" if n == 0 else f"{round(summary[f'success_{name}'] * n)}/{n}"


def moved_as_asked(records: list[dict]) -> list[str]:
    """``moved/asked`` for the slides and for the buttons over the records' objects (see the module's text)."""
    counts = {"slides": [0, 0], "buttons": [0, 0]}  # [moved as asked, asked]
    for record in records:
        for name, start, end in zip(record["objects"], record["initial_distance"], record["final_distance"]):
            if name in SLIDE_JOINTS and start > SLIDE_MOVED:
                counts["slides"][0] += end < start - SLIDE_MOVED
                counts["slides"][1] += 1
            elif name.startswith("button") and start > 0.5:  # a button's distance is 0 (matching) or 1
                counts["buttons"][0] += end < 0.5
                counts["buttons"][1] += 1
    return [f"{moved}/{asked}" for moved, asked in counts.values()]


def row(run: Path, metrics: dict, address: dict[str, int]) -> list:
    """One run's cells: success, each kind of episode's successes, the button press, the goals lost."""
    task = metrics["task"]
    records = with_directions(metrics["per_episode"], metrics["suite"], task, address)
    summary = summarise(records, task, 0)
    undone = sum(r["success_any_step"] and not r["success"] for r in records)
    press = [f"{summary['button_press']:.0%}"] if task == "scene-composite" else []
    cells = [cell(summary, name) for name in COLUMNS[task]]
    moved = moved_as_asked(records)
    return [run.name, f"{summary['success']:.0%}", *cells, *press, *moved, undone, len(records)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path)
    args = parser.parse_args()
    address = slide_addresses()
    rows: dict[str, list[list]] = {task: [] for task in COLUMNS}
    for run in args.runs:
        metrics = json.loads((run / "metrics.json").read_text())
        if metrics["task"] not in COLUMNS:
            raise SystemExit(f"{run} evaluated {metrics['task']}: give scene-direct or scene-composite evaluations")
        rows[metrics["task"]].append(row(run, metrics, address))
    for task, task_rows in rows.items():
        if task_rows:
            press = ["button press"] if task == "scene-composite" else []
            print(f"\n{task}\n")
            columns = ["run", "success", *COLUMNS[task], *press, *MOVED_COLUMNS]
            print_table([*columns, "at the goal once, not at the end", "episodes"], task_rows)


if __name__ == "__main__":
    main()
