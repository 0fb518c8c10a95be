"""The whole WorldDP pipeline as recipe runs in one directory (``stages``), its dry run (``dry_run``) and its
report (``report``); ``python -m worlddp.pipeline`` runs it (the same as ``recipes/pipeline.py``)."""

from worlddp.pipeline.stages import STAGE_CARD, Stage, plan_stages, run_pipeline

__all__ = ["STAGE_CARD", "Stage", "plan_stages", "run_pipeline"]
