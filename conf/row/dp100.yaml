# @package _global_
# The paper's row "DP100", from the runs of a pipeline directory (runs=DIR: recipes/pipeline.py experiment=tiny-table).
defaults:
  - override /method: dp
label: DP100
policy_run: ${runs}/policy100
