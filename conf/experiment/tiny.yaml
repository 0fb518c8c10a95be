# The laptop-scale WorldDP pipeline on cube-single: about 50 minutes on a 2-core CPU, small enough to
# finish, large enough to learn (OCE masks, world-model error well below copying, contact AUROC, DP chunks
# better than the zero and mean chunks). Each list holds Hydra overrides of that stage's recipe.
name: tiny
task: cube-single
collect: [episodes=60, episode_len=200, workers=2]          # 12 000 frames of plan-oracle play
render: [image_size=64, look=fast, workers=2]               # 64 px, no shadows or multisampling
backbone: [backbone=pixels, backbone.patch_size=4]          # offline pixel patches, a 16 x 16 grid
oce: [oce=cube-single, oce.decoder_hidden=192, batch_size=32, train.steps=1600, train.eval_every=400, threads=2]
dynamics: [batch_size=64, threads=2, dynamics.window=40, action_encoder.hidden=64, action_encoder.depth=2,
           action_encoder.heads=2, train.steps=1500, train.lr=3e-4, train.final_lr=1e-7, train.eval_every=500]
contact: [batch_size=256, threads=2, train.steps=1000, train.eval_every=250]
policy: [policy=dp40, policy.hidden=128, policy.depth=4, batch_size=64, threads=2, train.steps=2000, train.lr=3e-4,
         train.final_lr=1e-6, train.weight_decay=1e-6, train.eval_every=500]
evaluate: [episodes=6, workers=2, videos=2]                 # the first 6 episodes of the 50-episode test suite
planners: [pf, cem]                                          # WorldDP rows; DP40 is always evaluated too
also_evaluate: []                                            # more tasks to evaluate the same models on
