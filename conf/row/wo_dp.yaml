# @package _global_
# The paper's row "WorldDP w/o DP", from the runs of a pipeline directory (runs=DIR: recipes/pipeline.py experiment=tiny-table).
defaults:
  - override /method: mpc
label: WorldDP w/o DP
dynamics_run: ${runs}/dynamics
contact_run: ${runs}/contact
