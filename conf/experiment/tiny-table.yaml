# The tiny pipeline plus the paper's baselines and ablations, at laptop scale, for the full table of
# cube-single: `python recipes/pipeline.py experiment=tiny-table hydra.run.dir=DIR`. Run into the
# directory of a finished tiny pipeline, its stages are skipped (same settings) and only these run.
# The default tiny evaluations give the rows WorldDP (PF), WorldDP w/o PF (CEM) and DP40.
defaults:
  - tiny
  - _self_
name: tiny-table
table:
  patches: [pool=4]                                         # 16 x 16 pixel patches pooled to a 4 x 4 grid of 80-d tokens
  dynamics_patches: [batch_size=32, threads=2, dynamics.depth=6, dynamics.window=100, action_encoder.hidden=64,
                     action_encoder.depth=2, action_encoder.heads=2, train.steps=800, train.lr=3e-4, train.final_lr=1e-7,
                     train.eval_every=400]                   # DINO-WM's and w/o OCE's world model (gaps of 25 and 30 inside 100)
  contact_patches: [batch_size=256, threads=2, train.steps=500, train.eval_every=250]
  policy_patches: [policy=dp40, policy.hidden=128, policy.depth=4, batch_size=64, threads=2, train.steps=1000, train.lr=3e-4,
                   train.final_lr=1e-6, train.weight_decay=1e-6, train.eval_every=500]
  policy100: [policy=dp100, policy.hidden=128, policy.depth=4, batch_size=32, threads=2, train.steps=1000, train.lr=3e-4,
              train.final_lr=1e-6, train.weight_decay=1e-6, train.eval_every=500]   # DP100, and HECRL*'s tracker
  subgoals: [subgoals.spacing=100, subgoals.hidden=128, subgoals.depth=4, batch_size=64, threads=2, train.steps=1500,
             train.lr=3e-4, train.final_lr=1e-6, train.eval_every=500]             # one DP100 chunk per subgoal
  lewm: [lewm.image_size=64, lewm.patch_size=8, lewm.embed_dim=64, lewm.encoder_depth=4, lewm.encoder_heads=4,
         lewm.projector_hidden=256, lewm.predictor_depth=4, lewm.predictor_heads=4, lewm.sigreg_projections=256,
         action_encoder.hidden=64, action_encoder.depth=2, action_encoder.heads=2, batch_size=32, threads=2,
         train.steps=1000, train.lr=3e-4, train.final_lr=1e-6, train.weight_decay=1e-3, train.eval_every=500]
  rows: [dinowm, lewm, hecrl, dp100, wo_cp, wo_dp, wo_oce, image_cost, worlddp_dp100]
