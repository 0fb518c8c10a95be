# WorldDP: the planner's subgoals (conf/planner/) tracked by the diffusion policy.
name: worlddp
target: null          # null: the task's stages (one object at a time); image: every slot, the image-embedding cost
