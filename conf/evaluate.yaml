# python recipes/evaluate.py method=dp policy_run=RUN [suite=test|play|MANIFEST episodes=50]
method: dp            # dp (the diffusion policy alone; worlddp arrives with the hierarchical policy)
policy_run: ???       # a stage=policy run of recipes/train.py (its policy group, dp40 or dp100, is in the run)
suite: test           # test: the task's seeded 50-episode suite | play: frame -> frame play_offset later
                      # in held-out play episodes | a manifest path (recipes/make_suite.py)
episodes: 50
play_offset: 40
budget: null          # env steps per episode (null: the task's budget)
replan_every: null    # actions played per chunk before resampling (null: the whole chunk)
inference_steps: 10   # DDIM steps
seed: 0
threads: 1
