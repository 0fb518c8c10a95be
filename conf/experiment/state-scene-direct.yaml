# The entity-state track on the scene (see state-cube-single.yaml): one dataset and one set of models,
# evaluated on Scene-Single-Direct and on Scene-Single-Composite (also_evaluate).
defaults:
  - state-cube-single
  - _self_
name: state-scene-direct
task: scene-direct
collect: [episodes=600, episode_len=200, workers=2]        # 120 000 frames
evaluate_wm: [planner_horizon=2]                           # the scene's planner: 2 x 33 steps
also_evaluate: [scene-composite]
