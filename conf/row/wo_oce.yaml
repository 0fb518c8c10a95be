# @package _global_
# The paper's row "WorldDP w/o OCE", from the runs of a pipeline directory (runs=DIR: recipes/pipeline.py experiment=tiny-table).
defaults:
  - override /method: worlddp
label: WorldDP w/o OCE
policy_run: ${runs}/policy-patches
dynamics_run: ${runs}/dynamics-patches
contact_run: ${runs}/contact-patches
