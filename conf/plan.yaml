# python recipes/plan.py dynamics_run=RUN [contact_run=RUN] [planner=pf|cem|mppi] [task=...] [start=0 offset=60]
defaults:
  - planner: pf
  - _self_

task: cube-single     # the row of the paper's planner table to use (the world model's own task is checked)
dynamics_run: ???     # a stage=dynamics run of recipes/train.py
contact_run: null     # a stage=contact run on the same slots (null: no contact term)
episode: 0            # which held-out episode of the run's dataset
start: 0              # plan from this frame ...
offset: 99            # ... towards the frame this many steps later (T x gap: the planner's own span)
target: all           # all | most_changed | an object index | a list of them
seed: 0
threads: 1
