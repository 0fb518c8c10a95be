"""The pipeline's ``report.md``: success table, stage times, learning curves of every stage, pictures."""

from __future__ import annotations

import json
from pathlib import Path

from worlddp.eval.report import GRASP_LEGEND, comparison_table, diagnostics_table, gather, grasp_table
from worlddp.figures import bar_chart, line_chart
from worlddp.pipeline.stages import STAGE_CARD

WM_RATIOS, DP_RATIOS = ["error_ratio_1", "error_ratio_3"], ["ratio_to_zero", "ratio_to_mean"]
CURVES = {  # stage directory: (its training stage, title, the validation scalars plotted)
    "oce": ("oce", "OCE: validation mask IoU", ["miou", "iou_robot", "iou_background"]),
    "dynamics": ("dynamics", "world model: open-loop error / copying", WM_RATIOS),
    "contact": ("contact", "contact head: validation AUROC", None),  # every auroc_* scalar
    "policy": ("policy", "DP: sampled-chunk MSE / baseline chunk", DP_RATIOS),
    "policy-refine": ("policy", "DP trained further (policy_refine): sampled-chunk MSE / baseline chunk", DP_RATIOS),
    "dynamics-patches": (
        "dynamics",
        "patch-state world model (DINO-WM, w/o OCE): open-loop error / copying",
        WM_RATIOS,
    ),
    "policy-patches": ("policy", "DP on patch states (w/o OCE): sampled-chunk MSE / baseline chunk", DP_RATIOS),
    "policy100": ("policy", "DP100: sampled-chunk MSE / baseline chunk", DP_RATIOS),
    "subgoals": ("subgoals", "HECRL* subgoal generator: sampled-subgoal MSE / copying", ["ratio_to_copy"]),
    "lewm": ("lewm", "LeWM: open-loop embedding error / copying", WM_RATIOS),
}


def _read_curve(path: Path) -> tuple[list[float], list[float]]:
    rows = [line.split(",") for line in path.read_text().splitlines() if line.strip()]
    return [float(r[0]) for r in rows], [float(r[1]) for r in rows]


def _curves(stage_dir: Path, stage: str, names: list[str] | None) -> dict:
    scalars = stage_dir / stage / "scalars" / "val"
    if not scalars.exists():
        return {}
    files = sorted(scalars.glob("auroc_*.csv")) if names is None else [scalars / f"{n}.csv" for n in names]
    return {f.stem: _read_curve(f) for f in files if f.exists()}


def busy_seconds(spans: list[tuple[float, float]]) -> float:
    """The length of the union of (start, end) spans: time in which at least one stage ran, so that
    concurrent stages count once and the pauses between resumed runs not at all."""
    total, reach = 0.0, float("-inf")
    for start, end in sorted(spans):
        if end > reach:
            total += end - max(start, reach)
            reach = end
    return total


def stage_time_table(root: Path) -> list[str]:
    """Markdown lines: each stage's wall time in run order, and the pipeline's. A stage's card is written
    as it ends (its file time) and holds its wall time, which gives the stage's span."""
    ends = sorted((p.stat().st_mtime, p) for p in root.glob(f"*/{STAGE_CARD}"))  # run order
    if not ends:
        return []
    seconds = {p.parent.name: json.loads(p.read_text())["seconds"] for _, p in ends}
    total = busy_seconds([(end - seconds[p.parent.name], end) for end, p in ends])
    return [
        "## Time per stage",
        "",
        "| stage | seconds |",
        "|---|---|",
        *[f"| {name} | {s:.0f} |" for name, s in seconds.items()],
        f"| all, concurrent stages counted once | {total:.0f} ({total / 60:.1f} min) |",
        "",
    ]


def write_pipeline_report(root: Path, experiment: str) -> Path:
    lines = [f"# WorldDP pipeline: experiment {experiment}", ""]
    runs = gather([p for p in sorted(root.glob("eval-*")) if p.is_dir()])
    if runs:
        table, values = comparison_table(runs)
        lines += ["## Success rate (%), paper criterion", "", table, "![success](success.png)", ""]
        names = [f"{label} / {task}" for label, row in values.items() for task in row]
        bar_chart(
            "success rate (paper criterion)", names, [v / 100 for row in values.values() for v in row.values()]
        ).save(root / "success.png")
        lines += [
            "| run | success | OGBench success | plans | median s / plan | max s / plan | device |",
            "|---|---|---|---|---|---|---|",
        ]
        for r in runs:
            median = "–" if r.get("plan_seconds_median") is None else f"{r['plan_seconds_median']:.1f}"
            peak = "–" if r.get("plan_seconds_max") is None else f"{r['plan_seconds_max']:.1f}"
            lines.append(
                f"| {Path(r['run']).name} | {r['success']:.2f} | {r['success_ogbench']:.2f} | {r['plans']} | "
                f"{median} | {peak} | {r['device']} |"
            )
        lines += [
            "",
            "## Where the episodes fail",
            "",
            "Medians over episodes: the scored objects' final / initial distance to the goal; a subgoal's observed "
            "distance at "
            "the end of its tracking / the move it asked for; the plan's imagined / observed target cost. A failed "
            "episode is "
            "put at `planning` (plan ratio above 0.5), `tracking` (tracking ratio above 1) or `world model` "
            "(neither: the "
            "imagined and the real states part ways); `policy` for DP alone (worlddp.eval.diagnostics).",
            "",
            diagnostics_table(runs),
            "",
            "## Grasps",
            "",
            GRASP_LEGEND,
            "",
            grasp_table(runs),
        ]
        lines += [
            f"![{Path(r['run']).name}]({Path(r['run']).name}/distance.png)"
            for r in runs
            if (Path(r["run"]) / "distance.png").exists()
        ]
        lines.append("")
    lines += stage_time_table(root)
    lines += ["## Learning curves (validation)", ""]
    for stage, (logged_as, title, names) in CURVES.items():
        series = _curves(root / stage, logged_as, names)
        if series:
            line_chart(title, series).save(root / f"curve_{stage}.png")
            lines.append(f"![{stage}](curve_{stage}.png)")
    lines += ["", "## Pictures", ""]
    for picture in ("oce/oce_masks.png", "evaluate_wm/rollout.png"):
        if (root / picture).exists():
            lines.append(f"![{picture}]({picture})")
    lines += [
        "",
        *[f"- [{gif.parent.name}/{gif.name}]({gif.relative_to(root)})" for gif in sorted(root.glob("eval-*/*.gif"))],
        "",
    ]
    path = root / "report.md"
    path.write_text("\n".join(lines))
    return path
