# @package _global_
# The ablation "WorldDP w/o GC": WorldDP without the wrist-camera grasp correction, on the same episodes
# (runs=DIR: a pipeline directory, e.g. recipes/pipeline.py experiment=tiny).
defaults:
  - override /method: worlddp
label: WorldDP w/o GC
policy_run: ${runs}/policy
dynamics_run: ${runs}/dynamics
contact_run: ${runs}/contact
grasp_correction: false
