# DP100: the same policy with 100-step chunks (the paper's DP100 baseline and ablation).
defaults:
  - dp40
  - _self_
horizon: 100
imagined_goals: null  # a stage=dynamics run: a fraction of the goals are its predictions (not in the paper; README)
imagined_fraction: 0.5
