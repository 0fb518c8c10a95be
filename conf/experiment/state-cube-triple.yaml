# The entity-state track on cube-triple (see state-cube-single.yaml): three cube tokens, 600-step episodes
# of the trajectory suite (goal 300 steps later), one cube per planning stage.
defaults:
  - state-cube-single
  - _self_
name: state-cube-triple
task: cube-triple
collect: [episodes=600, episode_len=200, workers=2]        # 120 000 frames
evaluate: [workers=2, videos=0, planner.optim_steps=5]     # L = 5 (paper: 10): three times the steps of cube-single per episode
