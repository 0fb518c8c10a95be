# HECRL*: one subgoal at a time from a diffusion model over slots (subgoal_run, a stage=subgoals run),
# tracked by the diffusion policy (the paper's HECRL* tracks with DP100) for steps_per_subgoal steps.
name: hecrl
