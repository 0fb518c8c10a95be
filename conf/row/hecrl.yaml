# @package _global_
# The paper's row "HECRL*", from the runs of a pipeline directory (runs=DIR: recipes/pipeline.py experiment=tiny-table).
defaults:
  - override /method: hecrl
label: 'HECRL*'
policy_run: ${runs}/policy100
subgoal_run: ${runs}/subgoals
