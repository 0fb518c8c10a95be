# python recipes/collect.py task=cube-single episodes=100 out=data/cube-single [workers=2 ...]
# State-only play data (no rendering); rerun the same command to continue an interrupted run.
task: cube-single
episodes: 100        # healthy episodes to store (paper: 10 000 x 200 steps = 2 M frames)
episode_len: 200     # steps per episode (stable-worldmodel's recipe)
seed: 0
oracle: plan         # plan: OGBench "play" oracles (smoothed plan noise); markov: OGBench "noisy" oracles;
                     # replay: the recorded actions of replay_from's train episodes, each from a new start
replay_from: null    # oracle=replay: the play dataset directory whose actions are replayed
noise: 0.1           # plan noise, or the upper end of the per-episode Markov noise level
workers: 1           # collector worker processes
collector:
  backend: process   # process: local (MultiSyncCollector when workers > 1) | distributed: torch.distributed | ray
  options: {}        # the backend collector's own, e.g. {launcher: submitit, slurm_kwargs: {...}} for distributed
out: ???             # the dataset directory
