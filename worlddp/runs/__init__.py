"""Trained runs: reading a recipe run (its config and checkpoint), building each model from a run's config
(training and loading use the same builders), and loading trained models back with what they need at
run time (their state encoder, their rendition). Training lives in ``worlddp.train``; nothing here trains."""
