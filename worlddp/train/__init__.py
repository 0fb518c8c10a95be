"""One training loop shared by all stages: optimiser and schedule, checkpoints, resume, logging, progress."""
