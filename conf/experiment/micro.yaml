# A smoke-test pipeline (the test suite's): every stage at toy size, about two minutes on a 2-core CPU.
# It checks that the stages fit together; it learns nothing.
name: micro
task: cube-single
collect: [episodes=2, episode_len=24]
render: [image_size=32, look=fast]
backbone: [backbone=pixels, backbone.patch_size=4]
oce: [oce=cube-single, oce.decoder_hidden=32, batch_size=4, train.steps=4, train.eval_every=2, train.log_every=1]
dynamics: [batch_size=4, dynamics.depth=1, dynamics.window=12, action_encoder.hidden=32, action_encoder.depth=1,
           action_encoder.heads=2, train.steps=4, train.eval_every=2, train.log_every=1]
contact: [batch_size=4, train.steps=4, train.eval_every=2, train.log_every=1]
policy: [policy.horizon=8, policy.hidden=32, policy.depth=1, batch_size=4, train.steps=4, train.eval_every=2, train.log_every=1]
evaluate_wm: [planner_gap=3]                               # the planner's moves below, inside the 12-step windows
evaluate: [budget=10, videos=1, planner.num_candidates=8, planner.top_k=2, planner.optim_steps=1, planner.gap=3, steps_per_subgoal=4]
suites:                                                     # name: recipes/make_suite.py overrides
  trajectory: [episodes=1, offset=20]
planners: [pf]   # CEM by config: tests/test_planning.py (the plan recipe) and the wo_pf row (tests/test_baselines.py)
also_evaluate: []
