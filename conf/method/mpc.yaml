# WorldDP w/o DP: the planner (conf/planner/) optimises raw action chunks of `chunk` env steps on the
# slot world model with the object-centric cost, and the best plan is played open loop.
name: mpc
chunk: null           # env steps per chunk (null: the planner's gap)
execute: 2            # chunks played per plan before replanning from a fresh observation
budget: null          # chunks per episode (null: replan until the episode ends)
target: all           # the cost's objects (a flat planner looks at all of them)
