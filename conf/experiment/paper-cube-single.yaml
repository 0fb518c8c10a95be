# The paper's Cube-Single setting (appendix): 2 M frames at 224 px, DINOv2 ViT-S/14 (a local weights file:
# experiment.weights=PATH), OCE 3 slots x 64, CDiT depth 12 + action encoder 256/3/4, 100-step windows,
# DP depth 8 / 4 heads / 256 with 40-step chunks, planner T=3 Q=600 sigma=1.0 M=10 L=20 lambda=0.1.
# Steps are the paper's epochs over 2 M frames: dynamics 10 epochs at batch 128 (156 250 steps), contact
# 10 at 256 (78 125), DP 3 at 48 (125 000), OCE 10 at 64 (312 500).
name: paper-cube-single
task: cube-single
weights: ???                                                   # dinov2_vits14_pretrain.pth (see the README)
collect: [episodes=10000, episode_len=200, workers=16]
render: [image_size=224, look=faithful, workers=16]
backbone: [backbone=dinov2, "backbone.weights=${..weights}"]
oce: [oce=cube-single, batch_size=64, train.steps=312500, train.eval_every=5000, threads=1]
dynamics: [batch_size=128, dynamics.window=100, train.steps=156250, train.lr=1e-4, train.final_lr=1e-7, train.eval_every=5000]
contact: [batch_size=256, train.steps=78125, train.lr=1e-3, train.final_lr=1e-6, train.eval_every=5000]
policy: [policy=dp40, batch_size=48, train.steps=125000, train.lr=1e-4, train.weight_decay=1e-6, train.eval_every=5000]
evaluate_wm: []                                                # the planner's moves: 3 x 33 steps (2 x 33 for the scene)
evaluate: [workers=8, videos=4]
suites:                                                        # evaluation suites: recipes/make_suite.py overrides
  trajectory: [episodes=50]                                    # the paper's protocol (held-out play trajectories)
  layout: [episodes=50]                                        # random layouts
planners: [pf, cem]
also_evaluate: []
