# MPPI (as torchrl.modules.MPPIPlanner, return as advantage) at the PF's budget for the task.
defaults:
  - pf
  - _self_
name: mppi
temperature: 0.5     # weights exp(temperature * advantage) over the top-k, the advantage the standardised elite return
