# DINO-WM as the WorldDP paper's appendix runs it: patch-feature states (dynamics_run on a patch-state
# cache), flat CEM over raw chunks of 25 steps (300 samples, 30 elites, 10 iterations), 2 chunks
# executed per optimisation, 4 / 12 / 8 chunks in all, patch-feature MSE to the goal.
name: dinowm
chunk: 25
execute: 2
horizon: 4            # chunks planned ahead (shrinking to the budget left)
budget: {cube-single: 4, scene-direct: 4, cube-triple: 12, scene-composite: 8}
target: image
planner: {name: cem, num_candidates: 300, top_k: 30, optim_steps: 10, lambda_plan: 0.0}
