# python recipes/evaluate.py task=cube-single method=worlddp|dp planner=pf|cem|mppi policy_run=RUN \
#     dynamics_run=RUN contact_run=RUN [suite=test|play|MANIFEST episodes=50 workers=2]
defaults:
  - planner: pf
  - _self_

task: cube-single     # the task evaluated (its suite, budget, success criteria, planner table row)
method: worlddp       # worlddp (planner subgoals tracked by the DP) | dp (the DP alone, towards the goal)
policy_run: ???       # a stage=policy run of recipes/train.py (dp40 or dp100: the run carries its horizon)
dynamics_run: null    # method=worlddp: a stage=dynamics run on the same slot cache
contact_run: null     # method=worlddp: a stage=contact run (null: no contact term, the "w/o CP" ablation)
suite: test           # test: the task's seeded 50-episode suite | play: frame -> frame play_offset later
                      # in held-out play episodes | a manifest path (recipes/make_suite.py)
episodes: 50          # the suite's first episodes
play_offset: 40
budget: null          # env steps per episode (null: the task's, 200 / 600 / 200 / 400)
workers: 1            # collector processes (TorchRL MultiSyncCollector when > 1); same numbers as 1
videos: 2             # the first episodes saved as GIFs (camera | goal | current subgoal as masks)
steps_per_subgoal: null  # method=worlddp: env steps per subgoal (null: the DP's horizon, one chunk each)
stages: null          # method=worlddp: per-stage cost targets (null: the task's, e.g. one cube at a time)
replan_every: null    # DP actions played per chunk before resampling (null: the whole chunk)
inference_steps: 10   # DDIM steps
seed: 0
threads: 1
