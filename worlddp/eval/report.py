"""Results as a person reads them: one run's ``results.md``, and the comparison table of many runs in the
paper's layout (one row per method, one column per task) with a bar chart."""

from __future__ import annotations

import json
import statistics
from pathlib import Path

from worlddp.eval.grasps import HIGH, HOLD_WINDOW, LIFT, NEAR
from worlddp.figures import bar_chart

SUMMARY_KEYS = (
    "success",
    "success_ogbench",
    "at_least_1_cubes",
    "at_least_2_cubes",
    "at_least_3_cubes",
    "success_button",
    "success_drawer",
    "success_window",
    "button_press",
    "success_any_step",
    "episodes_start_contact",
    "success_start_contact",
    "episodes_start_free",
    "success_start_free",
    "median_final_over_initial",
    "median_tracking_ratio",
    "median_plan_ratio",
    "failures",
    "grasp_attempts",
    "grasp_attempts_near",
    "grasp_attempts_near_high",
    "grasps_held",
    "grasp_hold_rate",
    "episodes_with_held_grasp",
    "grasp_corrections",
    "grasp_correction_steps",
    "grasp_looks_nothing_in_reach",
    "plans",
    "plan_seconds_median",
    "plan_seconds_max",
    "wall_seconds",
)


def _fmt(value) -> str:
    return f"{value:.3f}" if isinstance(value, float) else str(value)


def _distances(values: list[float]) -> str:
    return " ".join(f"{v:.3f}" for v in values)


def _median(values: list[float]) -> str:
    return f"{statistics.median(values):.2f}" if values else "–"


def _header(*columns: str) -> list[str]:
    """A markdown table's heading and separator lines."""
    return ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]


def episode_table(records: list[dict]) -> str:
    """One row per episode: success, the scored objects' distances, tracking and plan ratios, failure level."""
    lines = _header(
        "episode",
        "success",
        "any step",
        "initial",
        "final",
        "best",
        "median tracking / move",
        "median plan ratio",
        "grasps held / attempts (corrections)",
        "failed at",
    )
    for r in records:
        tracking = [err / move for err, move in r.get("tracking", []) if move > 0]
        cells = [
            r["episode"],
            "yes" if r["success"] else "no",
            "yes" if r["success_any_step"] else "no",
            _distances(r["initial_distance"]),
            _distances(r["final_distance"]),
            _distances(r["best_distance"]),
            _median(tracking),
            _median(r.get("plan_ratios", [])),
            f"{r['grasps_held']} / {r['grasp_attempts']} ({r['grasp_corrections']})" if "grasp_attempts" in r else "–",
            r.get("failure_level") or "–",
        ]
        lines.append("| " + " | ".join(str(c) for c in cells) + " |")
    return "\n".join(lines) + "\n"


def results_markdown(metrics: dict) -> str:
    """One run: its settings, its scores and its episodes (distances of the scored objects to their goals:
    ``objects``, metres; scene buttons 0/1)."""
    settings = {k: v for k, v in metrics.items() if k not in SUMMARY_KEYS and k != "per_episode"}
    lines = ["| setting | value |", "|---|---|", *[f"| {k} | {_fmt(v)} |" for k, v in settings.items()], ""]
    lines += [
        "| metric | value |",
        "|---|---|",
        *[f"| {k} | {_fmt(metrics[k])} |" for k in SUMMARY_KEYS if k in metrics],
        "",
    ]
    records = metrics.get("per_episode", [])
    if records:
        lines += [
            f"Episodes (distances of {', '.join(records[0]['objects'])} to the goal):",
            "",
            episode_table(records),
            "![distance to the goal per step](distance.png)",
            "",
        ]
    return "\n".join(lines)


def diagnostics_table(runs: list[dict]) -> str:
    """Per run: success, success at any step, success apart for the episodes that start with the gripper
    touching an object and for the others, the median final / initial distance, the median tracking and
    plan ratios and the failed episodes per level."""
    lines = [
        "| run | suite | episodes | success | at any step | starting in contact (episodes) | starting free "
        "(episodes) | final / initial distance | tracking / move | plan ratio | failed at |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in runs:
        cell = lambda key: "–" if r.get(key) is None else f"{r[key]:.2f}"  # noqa: E731
        start = lambda name: f"{cell(f'success_start_{name}')} ({r.get(f'episodes_start_{name}', '–')})"  # noqa: E731
        failures = ", ".join(f"{level} {n}" for level, n in (r.get("failures") or {}).items()) or "–"
        lines.append(
            f"| {method_label(r)} | {r.get('suite_kind', '?')} | {r['episodes']} | {r['success']:.2f} | "
            f"{cell('success_any_step')} | {start('contact')} | {start('free')} | "
            f"{cell('median_final_over_initial')} | {cell('median_tracking_ratio')} | {cell('median_plan_ratio')} | "
            f"{failures} |"
        )
    return "\n".join(lines) + "\n"


BASELINE_NAMES = {"hecrl": "HECRL*", "mpc": "WorldDP w/o DP", "dinowm": "DINO-WM", "lewm": "LeWM"}
ROW_ORDER = (  # the paper's layout: baselines, WorldDP, then its ablations
    "DINO-WM",
    "LeWM",
    "HECRL*",
    "DP40",
    "DP100",
    "WorldDP",
    "WorldDP w/o PF (CEM)",
    "WorldDP w/o CP",
    "WorldDP w/o GC",
    "WorldDP w/o DP",
    "WorldDP w/o OCE",
    "WorldDP, image-embedding cost",
    "WorldDP (DP100)",
)


def method_label(metrics: dict) -> str:
    """The run's ``label`` (a ``row=`` config gives one), else one derived from its method."""
    if metrics.get("label"):
        return metrics["label"]
    if metrics["method"] == "dp":
        return f"DP{metrics.get('policy_horizon', '')}"
    if metrics["method"] == "worlddp":
        planner = metrics.get("planner", "?")
        label = "WorldDP" if planner == "pf" else f"WorldDP w/o PF ({planner.upper()})"
        return label + (" w/o GC" if metrics.get("grasp_correction") is False else "")
    return BASELINE_NAMES.get(metrics["method"], metrics["method"])


def column(metrics: dict) -> str:
    """A run's column in the tables: its task, and its suite unless that is the paper's trajectory suite."""
    kind = metrics.get("suite_kind", "trajectory")
    return metrics["task"] if kind == "trajectory" else f"{metrics['task']} ({kind})"


def gather(run_dirs: list[Path]) -> list[dict]:
    """The ``metrics.json`` of every run directory given (and of their subdirectories, e.g. a multirun)."""
    found = []
    for root in run_dirs:
        for path in sorted(Path(root).rglob("metrics.json")):
            metrics = json.loads(path.read_text())
            if "method" in metrics and "success" in metrics:
                found.append(metrics | {"run": str(path.parent)})
    return found


def comparison_table(runs: list[dict], key: str = "success") -> tuple[str, dict]:
    """Markdown table, success in % (rows: methods, columns: tasks), and {label: {task: value}}."""
    tasks = sorted({column(r) for r in runs})
    table: dict[str, dict[str, float]] = {}
    rank = lambda r: ROW_ORDER.index(method_label(r)) if method_label(r) in ROW_ORDER else len(ROW_ORDER)  # noqa: E731
    for r in sorted(runs, key=rank):
        table.setdefault(method_label(r), {})[column(r)] = 100 * r[key]
    lines = ["| method | " + " | ".join(tasks) + " |", "|---|" + "---|" * len(tasks)]
    for label, row in table.items():
        lines.append(f"| {label} | " + " | ".join(f"{row[t]:.0f}" if t in row else "–" for t in tasks) + " |")
    return "\n".join(lines) + "\n", table


PAPER_COLUMNS = (  # (heading, task, metric) of the paper's two result tables, side by side
    ("Cube-Single", "cube-single", "success"),
    ("Cube-Triple 1-cube", "cube-triple", "at_least_1_cubes"),
    ("Cube-Triple 2-cubes", "cube-triple", "at_least_2_cubes"),
    ("Cube-Triple 3-cubes", "cube-triple", "at_least_3_cubes"),
    ("Scene-Direct button", "scene-direct", "success_button"),
    ("Scene-Direct drawer", "scene-direct", "success_drawer"),
    ("Scene-Direct window", "scene-direct", "success_window"),
    ("Scene-Direct average", "scene-direct", "success"),
    ("Scene-Composite button press", "scene-composite", "button_press"),
    ("Scene-Composite full task", "scene-composite", "success"),
)
PAPER_RESULTS = {  # the paper's Tables 1 and 2 (success %, 50 episodes per task), in PAPER_COLUMNS' order
    "DINO-WM": (0, 62, 10, 0, 25, 23.53, 5.88, 18, 8, 0),
    "LeWM": (0, 74, 8, 0, 12.5, 11.76, 23.53, 16, 4, 0),
    "HECRL*": (98, 78, 34, 12, 31.25, 52.94, 5.88, 30, 60, 18),
    "DP40": (0, 42, 12, 0, 87.5, 35.29, 11.76, 44, 64, 0),
    "DP100": (98, 90, 32, 4, 50, 23.53, 5.88, 26, 78, 14),
    "WorldDP": (72, 100, 72, 30, 81.25, 76.47, 64.71, 74, 60, 20),
}


def paper_layout_table(runs: list[dict]) -> str:
    """Success (%) of the trajectory-suite runs in the paper's layout (cube-triple at least 1 / 2 / 3 cubes,
    scene-direct per category, scene-composite button press and full task), each cell ``ours (paper)``."""
    cells: dict[str, dict[int, float]] = {}
    for r in runs:
        if r.get("suite_kind", "trajectory") != "trajectory":
            continue
        for c, (_, task, metric) in enumerate(PAPER_COLUMNS):
            if r["task"] == task and r.get(metric) is not None:
                cells.setdefault(method_label(r), {})[c] = 100 * r[metric]
    rank = lambda label: ROW_ORDER.index(label) if label in ROW_ORDER else len(ROW_ORDER)  # noqa: E731
    lines = ["| method | " + " | ".join(h for h, _, _ in PAPER_COLUMNS) + " |", "|---|" + "---|" * len(PAPER_COLUMNS)]
    for label in sorted(set(cells) | set(PAPER_RESULTS), key=rank):
        ours, paper = cells.get(label, {}), PAPER_RESULTS.get(label)
        row = [f"{ours[c]:.0f}" if c in ours else "–" for c in range(len(PAPER_COLUMNS))]
        if paper is not None:
            row = [f"{cell} ({p:g})" for cell, p in zip(row, paper)]
        lines.append(f"| {label} | " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n"


GRASP_LEGEND = (
    "An attempt: the executed action starts closing an open gripper; near a cube: its pinch point within "
    f"{NEAR * 100:.0f} cm of a cube's centre horizontally, closing high: {HIGH * 100:.0f} cm or more above it; held: "
    f"a cube the gripper touches rose {LIFT * 100:.0f} cm within {HOLD_WINDOW} steps (worlddp.eval.grasps); "
    "corrections: the wrist-camera grasp correction's corrective moves."
)


def grasp_table(runs: list[dict]) -> str:
    """Per run: success, grasp attempts, held grasps (per attempt and per episode) and grasp corrections."""
    lines = _header(
        "run",
        "task",
        "grasp correction",
        "episodes",
        "success",
        "grasp attempts",
        "near a cube (closing high)",
        "held",
        "held / attempt",
        "episodes with a held grasp",
        "corrections (steps)",
        "looks with no cube in reach",
    )
    for r in runs:
        if r.get("grasp_attempts") is None:
            continue  # metrics written before the grasp diagnostics
        rate = "–" if r.get("grasp_hold_rate") is None else f"{r['grasp_hold_rate']:.2f}"
        near = f"{r['grasp_attempts_near']} ({r['grasp_attempts_near_high']})" if "grasp_attempts_near" in r else "–"
        lines.append(
            f"| {method_label(r)} | {r['task']} | {'on' if r.get('grasp_correction') else 'off'} | {r['episodes']} | "
            f"{r['success']:.2f} | {r['grasp_attempts']} | {near} | {r['grasps_held']} | {rate} | "
            f"{r['episodes_with_held_grasp']:.2f} | {r['grasp_corrections']} ({r['grasp_correction_steps']}) | "
            f"{r.get('grasp_looks_nothing_in_reach', '–')} |"
        )
    return "\n".join(lines) + "\n"


def write_report(run_dirs: list[Path], out_dir: Path) -> str:
    runs = gather(run_dirs)
    if not runs:
        raise FileNotFoundError(
            f"no evaluation metrics.json under {', '.join(map(str, run_dirs))}; run recipes/evaluate.py first"
        )
    text, table = comparison_table(runs)
    layout = paper_layout_table(runs)
    (out_dir / "report.md").write_text(
        f"Success rate (%), paper criterion, {len(runs)} runs\n\n{text}\n"
        "In the paper's layout (trajectory suites; in brackets the paper's own numbers, 224 px, 50 "
        f"episodes):\n\n{layout}\n"
        f"Where the episodes fail:\n\n{diagnostics_table(runs)}\n"
        f"Grasps. {GRASP_LEGEND}\n\n{grasp_table(runs)}"
    )
    names = [f"{label} / {task}" for label, row in table.items() for task in row]
    values = [row[task] / 100 for row in table.values() for task in row]
    bar_chart("success rate (paper criterion)", names, values).save(out_dir / "report.png")
    return text
