# python recipes/evaluate_wm.py dynamics_run=RUN [contact_run=RUN] [decoder_run=RUN]
dynamics_run: ???     # a finished `recipes/train.py stage=dynamics` run directory
contact_run: null     # optionally a `stage=contact` run on the same slot cache
decoder_run: null     # optionally a `stage=pixel_decoder` run on it: the rollout picture adds its images
data: null            # another dataset encoded like the run's entity tokens (e.g. action replay); null: the run's own
batch_size: 64
planner_gap: 33       # the planner's moves: T moves of gap env steps (conf/planner/pf.yaml), scored open loop
planner_horizon: 3    # ... (null planner_gap: skipped)
