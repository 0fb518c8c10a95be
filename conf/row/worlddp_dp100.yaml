# @package _global_
# The paper's row "WorldDP (DP100)", from the runs of a pipeline directory (runs=DIR: recipes/pipeline.py experiment=tiny-table).
defaults:
  - override /method: worlddp
label: 'WorldDP (DP100)'
policy_run: ${runs}/policy100
dynamics_run: ${runs}/dynamics
contact_run: ${runs}/contact
