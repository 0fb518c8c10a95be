# python recipes/collect.py task=cube-single episodes=100 out=data/cube-single [workers=2 ...]
# State-only play data (no rendering); rerun the same command to continue an interrupted run.
defaults:
  - planner: pf      # oracle=planner only: the world model's planner (planner.real_latents=true)
  - _self_

task: cube-single
episodes: 100        # healthy episodes to store (paper: 10 000 x 200 steps = 2 M frames)
episode_len: 200     # steps per episode (stable-worldmodel's recipe)
seed: 0
oracle: plan         # plan: OGBench "play" oracles (smoothed plan noise); markov: OGBench "noisy" oracles;
                     # replay: the recorded actions of replay_from's train episodes, each from a new start;
                     # planner: a world model's plans of real play chunks, from starts_from's frames towards the
                     # frames goal_offset steps later (the pairs its search picks, with what really follows)
replay_from: null    # oracle=replay: the play dataset directory whose actions are replayed
starts_from: null    # a play dataset whose train frames start the episodes (null: OGBench's own reset)
goal_offset: 100     # with starts_from: steps from a start frame to its goal (oracle=planner plans towards it)
dynamics_run: null   # oracle=planner: the stage=dynamics run (entity tokens) that plans
contact_run: null    # oracle=planner: its stage=contact run (null: no contact term)
noise: 0.1           # plan noise, or the upper end of the per-episode Markov noise level
workers: 1           # collector worker processes
collector:
  backend: process   # process: local (MultiSyncCollector when workers > 1) | distributed: torch.distributed | ray
  options: {}        # the backend collector's own, e.g. {launcher: submitit, slurm_kwargs: {...}} for distributed
out: ???             # the dataset directory
