# The goal-conditioned diffusion policy alone, towards the final goal image (DP40 or DP100: the run's horizon).
name: dp
