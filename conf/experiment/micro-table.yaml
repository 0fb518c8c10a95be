# The micro pipeline plus every baseline and ablation stage at toy size (the test suite's); learns nothing.
defaults:
  - micro
  - _self_
name: micro-table
table:
  patches: [pool=2]
  dynamics_patches: [batch_size=4, dynamics.depth=1, dynamics.window=12, action_encoder.hidden=32, action_encoder.depth=1,
                     action_encoder.heads=2, train.steps=2, train.eval_every=2, train.log_every=1]
  contact_patches: [batch_size=4, train.steps=2, train.eval_every=2, train.log_every=1]
  policy_patches: [policy.horizon=8, policy.hidden=32, policy.depth=1, batch_size=4, train.steps=2, train.eval_every=2, train.log_every=1]
  policy100: [policy=dp100, policy.horizon=12, policy.hidden=32, policy.depth=1, batch_size=4, train.steps=2, train.eval_every=2,
              train.log_every=1]
  subgoals: [subgoals.spacing=12, subgoals.goal_horizon=20, subgoals.hidden=32, subgoals.depth=1, batch_size=4, train.steps=2,
             train.eval_every=2, train.log_every=1]
  lewm: [lewm.image_size=32, lewm.patch_size=8, lewm.embed_dim=16, lewm.encoder_depth=1, lewm.encoder_heads=2, lewm.projector_hidden=16,
         lewm.predictor_depth=1, lewm.predictor_heads=2, lewm.stride=4, lewm.sigreg_projections=8, action_encoder.hidden=32,
         action_encoder.depth=1, action_encoder.heads=2, batch_size=4, train.steps=2, train.eval_every=2, train.log_every=1]
  rows: [dinowm, lewm, hecrl, dp100, wo_cp, wo_dp, wo_oce, image_cost, worlddp_dp100]
