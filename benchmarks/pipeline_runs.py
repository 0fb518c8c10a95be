"""The evaluation config of a pipeline directory's runs, for the benchmarks that replay its suite's episodes."""

from __future__ import annotations

from pathlib import Path

from hydra import compose, initialize_config_dir
from omegaconf import DictConfig

CONF = Path(__file__).resolve().parents[1] / "conf"


def evaluation_config(run: Path, task: str, overrides: list[str]) -> DictConfig:
    """recipes/evaluate.py's config for WorldDP with the PF on ``run``'s trajectory suite of ``task`` and its
    policy, dynamics and contact runs, with ``planner.optim_steps=10`` as the state experiments evaluate it;
    ``overrides`` (evaluate.py overrides) come last."""
    with initialize_config_dir(config_dir=str(CONF), version_base=None):
        return compose(
            "evaluate",
            overrides=[
                f"task={task}",
                f"suite={run}/suites/{task}-trajectory.json",
                f"policy_run={run}/policy",
                f"dynamics_run={run}/dynamics",
                f"contact_run={run}/contact",
                "planner=pf",
                "planner.optim_steps=10",
                *overrides,
            ],
        )
