# The entity-state track on cube-single: the whole WorldDP stack on one token per entity read from the
# simulator (worlddp.envs.entities), no rendering, no OCE; ten times the tiny pixel experiment's frames.
# Each list holds Hydra overrides of that stage's recipe (render, backbone and oce are unused on this track).
name: state-cube-single
task: cube-single
states: entities
collect: [episodes=600, episode_len=200, workers=2]        # 120 000 frames of plan-oracle play (10 x tiny)
# Play's recorded actions replayed from new starts (recipes/collect.py oracle=replay), half of each world-model batch:
# the collection's overrides, e.g. [episodes=300, seed=1, workers=2]; [] for none.
action_replay: []
# More world models on the world model's latent actions (its action encoder frozen, a CDiT each), one list of
# dynamics overrides per member, e.g. [[train.seed=1]]: WorldDP's imagined frames then cost the least favourable
# member's prediction (recipes/evaluate.py ensemble_runs=); [] for none.
ensemble: []
# The DP trained further from the policy stage's weights (stage policy-refine, policy.init_from), with these
# overrides after the policy stage's, e.g. ["policy.contact_focus=[button_0,button_1,drawer,window]"]; every
# evaluation then uses it. [] for none.
policy_refine: []
render: []
backbone: []
oce: []
# The world model: 5 frames at random increasing steps in 100; the CDiT gets a 128-wide embedding of the 9-d tokens.
dynamics: [batch_size=64, threads=1, dynamics.window=100, dynamics.hidden=128, dynamics.depth=6, action_encoder.hidden=64,
           action_encoder.depth=2, action_encoder.heads=2, train.steps=3000, train.lr=3e-4, train.final_lr=1e-7, train.eval_every=1000]
contact: [batch_size=256, threads=1, train.steps=1000, train.eval_every=250]
# The DP: no dropout and a 10x learning rate for its few thousand steps (Chi et al.'s 0.3 and the paper's 1e-4 suit
# 100 000+ steps): at 1 000 steps its sampled chunks are 0.69 of the zero chunk's MSE, against 1.27 with those
# (benchmarks/dp_training.py), and a step costs two thirds.
policy: [policy=dp40, policy.hidden=128, policy.depth=4, policy.dropout=0.0, batch_size=64, threads=1, train.steps=6000,
         train.lr=3e-3, train.final_lr=1e-6, train.weight_decay=1e-6, train.eval_every=1000]
# The three trainings read only the state cache: they run at the same time, one thread each (two cores here).
concurrent: [dynamics, contact, policy]
evaluate_wm: []                                             # the planner's moves: 3 x 33 steps
# L = 10 (paper: 20) to fit the hour; no images, so no videos. The running cost (not in the paper; conf/planner/pf.yaml):
# with the terminal cost the first subgoal often lets a cube that starts in the gripper go (README, "A cost on every
# imagined frame": 36 % -> 48 % on the test suite, 34 % -> 48 % on a validation suite, same models).
# Grasp-first (not in the paper; conf/evaluate.yaml): from a start where the contact head sees the cube free, the first
# plan is made towards its grasp, so that a carry the world model imagines costs instead of paying (README, "What has
# been tried": 48 % -> 78 % on the validation suite, 48 % -> 70 % on the test suite, same models).
evaluate: [workers=2, videos=0, planner.optim_steps=10, planner.running_cost=true, grasp_first=true]
suites:
  trajectory: [episodes=50]                                 # the paper's protocol: the state 100 steps later in held-out play
planners: [pf]                                              # WorldDP (PF); DP40 is always evaluated too
also_evaluate: []
ablations: []                                               # conf/row/ rows also evaluated on every suite (e.g. [wo_gc]: about 12 more minutes)
