# The entity-state track on cube-triple (see state-cube-single.yaml): three cube tokens, 600-step episodes
# of the trajectory suite (goal 300 steps later), one cube per planning stage.
defaults:
  - state-cube-single
  - _self_
name: state-cube-triple
task: cube-triple
collect: [episodes=600, episode_len=200, workers=2]        # 120 000 frames
# 600-step episodes to evaluate: fewer training steps than cube-single, to fit the hour (1 500 dynamics steps:
# 59.4 min on 2 cores, against 67.6 with 2 000; README, "state-cube-triple as it stands").
dynamics: [batch_size=64, threads=1, dynamics.window=100, dynamics.hidden=128, dynamics.depth=6, action_encoder.hidden=64,
           action_encoder.depth=2, action_encoder.heads=2, train.steps=1500, train.lr=3e-4, train.final_lr=1e-7, train.eval_every=500]
policy: [policy=dp40, policy.hidden=128, policy.depth=4, policy.dropout=0.0, batch_size=64, threads=1, train.steps=3000,
         train.lr=3e-3, train.final_lr=1e-6, train.weight_decay=1e-6, train.eval_every=1000]   # as state-cube-single's
# Grasp-first as in state-cube-single: each stage whose cube the contact head sees free first plans its grasp.
evaluate: [workers=2, videos=0, planner.optim_steps=5, planner.running_cost=true, grasp_first=true]  # L = 5 (paper: 10): 3x cube-single's steps
