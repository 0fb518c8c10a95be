# CEM (as torchrl.modules.CEMPlanner) at the PF's budget for the task: Q candidates, top-k = M, L steps.
defaults:
  - pf
  - _self_
name: cem
