# @package _global_
# The paper's row "WorldDP", from the runs of a pipeline directory (runs=DIR: recipes/pipeline.py experiment=tiny-table).
defaults:
  - override /method: worlddp
label: WorldDP
policy_run: ${runs}/policy
dynamics_run: ${runs}/dynamics
contact_run: ${runs}/contact
