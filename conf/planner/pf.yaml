# The paper's particle filter; T, Q, sigma, M, L and lambda_plan come from its table (Appendix,
# "Planning Parameters") for the task of the run: override any of them, e.g. planner.optim_steps=5.
name: pf
paper:
  cube-single:    {planning_horizon: 3, num_candidates: 600, sigma: 1.0, top_k: 10, optim_steps: 20, lambda_plan: 0.1}
  cube-triple:    {planning_horizon: 3, num_candidates: 600, sigma: 0.5, top_k: 10, optim_steps: 10, lambda_plan: 0.05}
  scene-direct:   {planning_horizon: 2, num_candidates: 600, sigma: 0.1, top_k: 10, optim_steps: 10, lambda_plan: 0.1}
  scene-composite: {planning_horizon: 2, num_candidates: 600, sigma: 0.1, top_k: 10, optim_steps: 10, lambda_plan: 0.1}
planning_horizon: ${.paper.${task}.planning_horizon}   # T
num_candidates: ${.paper.${task}.num_candidates}       # Q
sigma: ${.paper.${task}.sigma}
top_k: ${.paper.${task}.top_k}                         # M (elites)
optim_steps: ${.paper.${task}.optim_steps}             # L
lambda_plan: ${.paper.${task}.lambda_plan}
lambda_motion: 0.0   # not in the paper: each imagined move also pays lambda_motion x the object motion the contact
                     # head does not explain (worlddp.planning.cost.unexplained_motion); needs a contact run
running_cost: false  # not in the paper: rank plans by the cost summed over every imagined frame, not the last one's
                     # (a plan that lets a held cube go and imagines taking it again later then costs more)
gap: 33              # env steps per latent action (not in the paper): T x gap must fit the world model's
                     # training windows (100 steps: 3 x 33 = 99), checked when the planner is built
history: 1           # frames of slot history in the latent state
keep_means: true     # the particles are candidates of the next step too (pseudo-code: false)
anneal: 0.1          # the last iteration's sigma as a fraction of the first, geometric (1: the paper's constant sigma);
                     # a constant sigma cannot refine a plan (benchmarks/planners_quadratic.py)
seeds: play          # play: the first iteration ranks Q real sequences of T play chunks | nearby: the Q that
                     # started nearest the current state | keypoints: the paper's straight paths to workspace
                     # keypoints | none: start at the prior's mean
prior: true          # search where the latents of real play chunks of gap steps live (sigma in units of their spread)
real_latents: false  # not in the paper: replace each candidate latent by the nearest of the prior's real chunks, so
                     # plans combine only motions play made (the box alone holds latents far from any of them)
temperature: 0.5     # MPPI (unused by the PF)
compile: false       # torch.compile the CDiT step (benchmarks/planning.py --compile)
bf16: false          # bfloat16 autocast of the CDiT step (states and costs stay float32)
