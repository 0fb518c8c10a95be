# @package _global_
# The paper's row "WorldDP w/o PF (CEM)", from the runs of a pipeline directory (runs=DIR: recipes/pipeline.py experiment=tiny-table).
defaults:
  - override /method: worlddp
  - override /planner: cem
label: 'WorldDP w/o PF (CEM)'
policy_run: ${runs}/policy
dynamics_run: ${runs}/dynamics
contact_run: ${runs}/contact
