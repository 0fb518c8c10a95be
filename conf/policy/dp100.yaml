# DP100: the same policy with 100-step chunks (the paper's DP100 baseline and ablation).
defaults:
  - dp40
  - _self_
horizon: 100
