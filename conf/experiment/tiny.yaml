# The laptop-scale WorldDP pipeline on cube-single: under an hour on a 2-core CPU, small enough to finish,
# large enough to learn (OCE masks, world-model error well below copying at the planner's moves, contact
# AUROC, DP chunks better than the zero and mean chunks). Each list holds Hydra overrides of that stage's recipe.
name: tiny
task: cube-single
collect: [episodes=60, episode_len=200, workers=2]          # 12 000 frames of plan-oracle play
render: [image_size=64, look=fast, workers=2]               # 64 px, no shadows or multisampling
backbone: [backbone=pixels, backbone.patch_size=4]          # offline pixel patches, a 16 x 16 grid
oce: [oce=cube-single, oce.decoder_hidden=192, batch_size=32, train.steps=1600, train.eval_every=400, threads=2]
# The world model: 5 frames at random increasing steps in 100 (the paper), which covers the planner's 3 moves of 33.
dynamics: [batch_size=64, threads=2, dynamics.window=100, action_encoder.hidden=64,
           action_encoder.depth=2, action_encoder.heads=2, train.steps=1500, train.lr=3e-4, train.final_lr=1e-7, train.eval_every=500]
contact: [batch_size=256, threads=2, train.steps=1000, train.eval_every=250]
policy: [policy=dp40, policy.hidden=128, policy.depth=4, batch_size=64, threads=2, train.steps=3000, train.lr=3e-4,
         train.final_lr=1e-6, train.weight_decay=1e-6, train.eval_every=500]
evaluate_wm: []                                             # the planner's moves: 3 x 33 steps (conf/evaluate_wm.yaml)
evaluate: [workers=2, videos=2, planner.optim_steps=10]     # L = 10 particle-filter iterations (paper: 20) to fit the hour
suites:                                                     # evaluation suites: recipes/make_suite.py overrides
  trajectory: [episodes=20]                                 # the paper's protocol: goal = the state 100 steps later in held-out play
  layout: [episodes=6]                                      # random layouts of start and goal (the first 6 of 50)
planners: [pf, cem]                                          # WorldDP rows; DP40 is always evaluated too
also_evaluate: []                                            # more tasks to evaluate the same models on
ablations: [wo_gc]                                           # conf/row/ rows also evaluated on every suite: WorldDP w/o the grasp correction
