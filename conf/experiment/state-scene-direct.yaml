# The entity-state track on the scene (see state-cube-single.yaml): one dataset and one set of models,
# evaluated on Scene-Single-Direct and on Scene-Single-Composite (also_evaluate).
defaults:
  - state-cube-single
  - _self_
name: state-scene-direct
task: scene-direct
collect: [episodes=600, episode_len=200, workers=2]        # 120 000 frames
# Seven tokens, and two tasks to evaluate (composite: 400-step episodes): fewer training steps than cube-single, to fit the hour.
dynamics: [batch_size=64, threads=1, dynamics.window=100, dynamics.hidden=128, dynamics.depth=6, action_encoder.hidden=64,
           action_encoder.depth=2, action_encoder.heads=2, train.steps=2500, train.lr=3e-4, train.final_lr=1e-7, train.eval_every=500]
# The contact head: 10 000 steps (21 passes over the play, the paper trains 10; 55 s). At cube-single's 1 000 its
# recall at 0.5 on the held-out play is 0.00 for the buttons, 0.58 drawer, 0.15 window, touched in 1-3 % of the frames;
# at 10 000, 0.72 / 0.79 / 0.77 / 0.61 (benchmarks/contact_recall.py --contact).
# Chosen again on the validation suites of both scene tasks (ssd3, with the hold): 10 + 2 of 40 against 9 + 0
# at 1 000 (docs/entity-track.md, "The scene's contact head chosen on validation suites").
contact: [batch_size=256, threads=1, train.steps=10000, train.eval_every=2500]
policy: [policy=dp40, policy.hidden=128, policy.depth=4, policy.dropout=0.0, batch_size=64, threads=1, train.steps=3000,
         train.lr=3e-3, train.final_lr=1e-6, train.weight_decay=1e-6, train.eval_every=1000]   # as state-cube-single's
# The DP trained 3 000 steps more with half of each batch straddling a touch of a button, the drawer or the window
# (policy.contact_focus; not in the paper): on ssd3's rebuilt models the two scene validation suites sum to 11 of 40
# against 9 (scene-direct 50 % against 40 %, the drawer opened in 2 of 4 against 0; composite 1 against 1 of 20;
# docs/entity-track.md, "The DP trained on pairs that straddle a contact"). Every evaluation, DP40's too, uses it.
policy_refine: [train.lr=1e-3, "policy.contact_focus=[button_0,button_1,drawer,window]"]
evaluate_wm: [planner_horizon=2]                           # the scene's planner: 2 x 33 steps
# The paper's terminal cost here: with the running cost (state-cube-single.yaml) scene-direct scored 30 % against 34 %
# (README, "A cost on every imagined frame").
# Holding at the goal (not in the paper; conf/evaluate.yaml): on ssd3's models 38 -> 48 % (5 episodes gained, none
# lost; docs/entity-track.md, "Where scene-direct fails"), 50 % since the hold keeps the pose (one more gained, none
# lost; "A hold that keeps the pose"). On composite (also_evaluate) it holds only where every scored
# object is nearer its goal than the success tolerances (with this play's token scales): on ssd3's models
# it held in the four solved episodes only (8 %; "Scene-composite with the experiment's present settings").
evaluate: [workers=2, videos=0, planner.optim_steps=10, hold_at_goal=true]
# Scene-direct only: a free start plans a reach to the button to toggle first (grasp-first for the buttons; not
# in the paper). Reach-first for every object traded slides for buttons on the old ssd3's test suite and the
# rebuilt one's validation suite; for the buttons alone, on that validation suite: 12 of 20 against 10 (button
# 0 2/6 -> 4/6, the drawer openings kept), and on the test suite 54 % against 40 % (10 gained, 3 lost;
# docs/entity-track.md, "Reach-first for the buttons only"). Composite keeps the shared settings: its validation
# suite rejected reach-first ("The scene's contact head chosen on validation suites").
evaluate_task:
  scene-direct: ["grasp_first=[button_0,button_1]", leave_placed=true]
also_evaluate: [scene-composite]
