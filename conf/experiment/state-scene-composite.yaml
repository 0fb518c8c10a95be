# Scene-Single-Composite on the entity-state track: the models of state-scene-direct (run that experiment:
# it evaluates both scene tasks); this one trains its own on the same play and evaluates composite only.
defaults:
  - state-scene-direct
  - _self_
name: state-scene-composite
task: scene-composite
also_evaluate: []
evaluate_task: null   # scene-direct's own evaluation settings (state-scene-direct.yaml) do not apply
