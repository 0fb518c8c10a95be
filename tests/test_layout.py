"""The house: which package may import which. Inference never rests on training, and no two packages
import each other (directly or round a loop)."""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "worlddp"
BELOW_TRAINING = ("planning", "policy", "data", "eval", "modules", "envs", "runs")


def _imports(path: Path) -> set[str]:
    """The worlddp modules a file imports (at any depth of the file: function-level imports count too)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("worlddp"):
            found.add(node.module)
        elif isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.startswith("worlddp")}
    return found


def _room(module: str) -> str:
    """``worlddp.planning.cost`` -> ``planning``; a top-level module is its own room."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else parts[0]


def package_graph() -> dict[str, set[str]]:
    graph: dict[str, set[str]] = {}
    for path in PACKAGE.rglob("*.py"):
        room = _room(".".join(path.relative_to(PACKAGE.parent).with_suffix("").parts))
        graph.setdefault(room, set()).update(_room(m) for m in _imports(path) if _room(m) not in (room, "worlddp"))
    return graph


def test_no_package_below_training_imports_worlddp_train():
    offenders = [
        f"{path.relative_to(PACKAGE.parent)} imports {module}"
        for path in PACKAGE.rglob("*.py")
        if path.relative_to(PACKAGE).parts[0] in BELOW_TRAINING
        for module in _imports(path)
        if module == "worlddp.train" or module.startswith("worlddp.train.")
    ]
    assert not offenders, offenders


def test_no_import_cycles_between_packages():
    graph = package_graph()
    cycles = []

    def visit(room: str, trail: list[str]) -> None:
        for target in sorted(graph.get(room, ())):
            if target in trail:
                cycles.append(" -> ".join(trail[trail.index(target) :] + [target]))
            elif len(trail) < len(graph):
                visit(target, trail + [target])

    for room in graph:
        visit(room, [room])
    assert not cycles, sorted(set(cycles))


def test_the_walk_sees_a_real_import():
    graph = package_graph()
    assert "runs" in graph["eval"] and "modules" in graph["data"] and "runs" in graph["train"], (
        "the graph is read from the code"
    )
