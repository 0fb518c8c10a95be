# @package _global_
# The paper's row "WorldDP w/o CP", from the runs of a pipeline directory (runs=DIR: recipes/pipeline.py experiment=tiny-table).
defaults:
  - override /method: worlddp
label: WorldDP w/o CP
policy_run: ${runs}/policy
dynamics_run: ${runs}/dynamics
contact_run: null
