# @package _global_
# The paper's row "LeWM", from the runs of a pipeline directory (runs=DIR: recipes/pipeline.py experiment=tiny-table).
defaults:
  - override /method: lewm
label: LeWM
dynamics_run: ${runs}/lewm
