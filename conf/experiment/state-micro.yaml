# A smoke test of the entity-state track (the test suite's): every stage at toy size; it learns nothing.
defaults:
  - micro
  - _self_
name: state-micro
states: entities
dynamics: [batch_size=4, dynamics.depth=1, dynamics.hidden=16, dynamics.heads=2, dynamics.window=12, action_encoder.hidden=32,
           action_encoder.depth=1, action_encoder.heads=2, train.steps=4, train.eval_every=2, train.log_every=1]
planners: [pf]
concurrent: [dynamics, contact, policy]   # trained at the same time, as the state experiments do
ablations: [wo_gc]     # the grasp-correction ablation, on the same episodes
