# LeWM: its jointly trained pixel encoder and predictor (dynamics_run, a stage=lewm run), planned
# exactly as DINO-WM (the WorldDP paper's appendix).
defaults:
  - dinowm
  - _self_
name: lewm
