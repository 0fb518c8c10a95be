"""Evaluation: figures now; the harness, metrics and reports arrive with the hierarchical policy."""
