# MPPI (as torchrl.modules.MPPIPlanner, return as advantage) at the PF's budget for the task.
defaults:
  - pf
  - _self_
name: mppi
temperature: 1.0     # weights exp(temperature * return) over the top-k
