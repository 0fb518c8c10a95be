"""Results as a person reads them: one run's ``results.md``, and the comparison table of many runs in the
paper's layout (one row per method, one column per task) with a bar chart."""

from __future__ import annotations

import json
from pathlib import Path

from worlddp.eval.figures import bar_chart

SUMMARY_KEYS = (
    "success", "success_ogbench", "at_least_1_cubes", "at_least_2_cubes", "at_least_3_cubes", "success_button", "success_drawer",
    "success_window", "button_press", "plans", "plan_seconds_median", "plan_seconds_max", "wall_seconds",
)


def _fmt(value) -> str:
    return f"{value:.3f}" if isinstance(value, float) else str(value)


def results_markdown(metrics: dict) -> str:
    """One run: its settings and its scores."""
    settings = {k: v for k, v in metrics.items() if k not in SUMMARY_KEYS and k != "per_episode"}
    lines = ["| setting | value |", "|---|---|", *[f"| {k} | {_fmt(v)} |" for k, v in settings.items()], ""]
    lines += ["| metric | value |", "|---|---|", *[f"| {k} | {_fmt(metrics[k])} |" for k in SUMMARY_KEYS if k in metrics], ""]
    return "\n".join(lines)


BASELINE_NAMES = {"hecrl": "HECRL*", "mpc": "WorldDP w/o DP", "dinowm": "DINO-WM", "lewm": "LeWM"}
ROW_ORDER = (  # the paper's layout: baselines, WorldDP, then its ablations
    "DINO-WM", "LeWM", "HECRL*", "DP40", "DP100", "WorldDP", "WorldDP w/o PF (CEM)", "WorldDP w/o CP", "WorldDP w/o DP",
    "WorldDP w/o OCE", "WorldDP, image-embedding cost", "WorldDP (DP100)",
)


def method_label(metrics: dict) -> str:
    """The run's ``label`` (a ``row=`` config gives one), else one derived from its method."""
    if metrics.get("label"):
        return metrics["label"]
    if metrics["method"] == "dp":
        return f"DP{metrics.get('policy_horizon', '')}"
    if metrics["method"] == "worlddp":
        planner = metrics.get("planner", "?")
        return "WorldDP" if planner == "pf" else f"WorldDP w/o PF ({planner.upper()})"
    return BASELINE_NAMES.get(metrics["method"], metrics["method"])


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
    tasks = sorted({r["task"] for r in runs})
    table: dict[str, dict[str, float]] = {}
    rank = lambda r: ROW_ORDER.index(method_label(r)) if method_label(r) in ROW_ORDER else len(ROW_ORDER)  # noqa: E731
    for r in sorted(runs, key=rank):
        table.setdefault(method_label(r), {})[r["task"]] = 100 * r[key]
    lines = ["| method | " + " | ".join(tasks) + " |", "|---|" + "---|" * len(tasks)]
    for label, row in table.items():
        lines.append(f"| {label} | " + " | ".join(f"{row[t]:.0f}" if t in row else "–" for t in tasks) + " |")
    return "\n".join(lines) + "\n", table


def write_report(run_dirs: list[Path], out_dir: Path) -> str:
    runs = gather(run_dirs)
    if not runs:
        raise FileNotFoundError(f"no evaluation metrics.json under {', '.join(map(str, run_dirs))}; run recipes/evaluate.py first")
    text, table = comparison_table(runs)
    (out_dir / "report.md").write_text(f"Success rate (%), paper criterion, {len(runs)} runs\n\n" + text)
    names = [f"{label} / {task}" for label, row in table.items() for task in row]
    values = [row[task] / 100 for row in table.values() for task in row]
    bar_chart("success rate (paper criterion)", names, values).save(out_dir / "report.png")
    return text
