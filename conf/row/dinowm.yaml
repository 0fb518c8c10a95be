# @package _global_
# The paper's row "DINO-WM", from the runs of a pipeline directory (runs=DIR: recipes/pipeline.py experiment=tiny-table).
defaults:
  - override /method: dinowm
label: DINO-WM
dynamics_run: ${runs}/dynamics-patches
