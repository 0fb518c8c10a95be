# @package _global_
# The paper's row "DP40", from the runs of a pipeline directory (runs=DIR: recipes/pipeline.py experiment=tiny-table).
defaults:
  - override /method: dp
label: DP40
policy_run: ${runs}/policy
