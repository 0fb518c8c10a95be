# python recipes/evaluate.py task=cube-single method=worlddp|dp|hecrl|mpc|dinowm|lewm planner=pf|cem|mppi \
#     policy_run=RUN dynamics_run=RUN contact_run=RUN [suite=trajectory|layout|play|MANIFEST episodes=50 workers=2]
# python recipes/evaluate.py -m row=worlddp,wo_pf,... runs=PIPELINE_DIR     (the paper's rows: conf/row/)
defaults:
  - planner: pf
  - method: worlddp   # conf/method/: worlddp | dp | hecrl | mpc (w/o DP) | dinowm | lewm
  - _self_
  - row: null  # conf/row/: a paper row (method, planner and runs under `runs`), over the keys above

task: cube-single     # the task evaluated (its suite, budget, success criteria, planner table row)
label: null           # the method's name in tables (null: from the method and its settings)
runs: null            # row=...: the pipeline directory whose stage runs the row reads
policy_run: null      # a stage=policy run of recipes/train.py (dp40 or dp100: the run carries its horizon)
dynamics_run: null    # worlddp, mpc: a stage=dynamics run on the same state cache; dinowm: on a patch cache; lewm: a stage=lewm run
contact_run: null     # worlddp, mpc: a stage=contact run (null: no contact term, the "w/o CP" ablation)
ensemble_runs: []     # worlddp, mpc: stage=dynamics runs trained on dynamics_run's latent actions
                      # (dynamics.action_encoder_from=DYNAMICS_RUN, another train.seed): each imagined frame costs what
                      # the least favourable CDiT predicts (needs planner.running_cost=true; not in the paper)
subgoal_run: null     # hecrl: a stage=subgoals run on the policy's slot cache
decoder_run: null     # worlddp, hecrl: a stage=pixel_decoder run on the policy's slot cache; the GIFs add its subgoal images
suite: trajectory     # trajectory: the paper's protocol, frame -> the state trajectory_offset steps later in
                      # held-out oracle play episodes | layout: the task's seeded random layouts | play: frame ->
                      # frame play_offset later in held-out episodes of the play data | a manifest (recipes/make_suite.py)
episodes: 50          # the suite's first episodes
trajectory_offset: null  # null: the task's (worlddp.data.trajectory_suite.TRAJECTORY_OFFSET: 100 / 300 / 100 / 200)
play_offset: 40
budget: null          # env steps per episode (null: trajectory suites twice their offset; else the task's, 200 / 600 / 200 / 400)
workers: 1            # collector workers; the same numbers for any count and backend
collector:
  backend: process    # process: local (MultiSyncCollector when workers > 1) | distributed: torch.distributed | ray
  options: {}         # the backend collector's own, e.g. {launcher: submitit, slurm_kwargs: {...}} for distributed
device: cpu           # where the policies run (cuda: encoders, planner and DP on the GPU; the envs stay on the CPU)
videos: 2             # the first episodes saved as GIFs (camera | goal | current subgoal as masks)
steps_per_subgoal: null  # env steps each subgoal is tracked (null: worlddp the planner's gap, the time one latent
                         # action stands for; hecrl the DP's horizon, one chunk each)
slide_gap: null       # worlddp, entity-state scene: while the drawer's or window's handle is touched (the contact head
                      # sees it, or the end effector is at it), plan with planner.gap=slide_gap over slide_horizon
slide_horizon: 4      # moves, each subgoal tracked slide_gap steps (null: one time scale; not in the paper)
slide_coupling: null  # m: with slide_gap, that planner's moves that slide the drawer or window while the imagined end
                      # effector ends farther than this from its handle pay twice the slide's move (null: off)
behind_ratio: 0.5     # worlddp: replan from the observation when a subgoal's tracking ends farther from it than
                      # this fraction of the move it asked for (null: never; the plan's subgoals run out first)
skip_placed: null     # worlddp: plan past the stages whose objects are all placed (within 0.1 of the largest start
                      # distance; null: the task's, on for cube-triple only; not in the paper)
leave_placed: false   # worlddp: once the object the contact term asks to touch is placed (within 0.1 of its start
                      # distance), ask for no contact instead (not in the paper: its reference keeps asking)
grasp_first: false    # worlddp, entity states: from a start where the contact head sees the object free, plan towards
                      # its grasp first (a cube held where it lies; the scene: a button's top or a handle reached),
                      # every object where it is (worlddp.planning.grasp_goal; not in the paper); true: for every
                      # object, [NAME, ...]: for the named objects only, e.g. [button_0,button_1]
hold_at_goal: false   # worlddp: where the observed states put every scored object at its goal (within a tenth of
                      # its start distance), the arm keeps the pose where the goal was reached (worlddp.policy.hold;
                      # not in the paper)
stages: null          # worlddp: per-stage cost targets (null: the task's, e.g. one cube at a time)
replan_every: null    # DP actions played per chunk before resampling (null: worlddp 10, closed loop on each subgoal;
                      # dp and hecrl the whole chunk)
inference_steps: 10   # DDIM steps
compile: false        # torch.compile the DP denoiser (the planner's CDiT step: planner.compile=true)
grasp_correction: null  # the wrist-camera grasp correction between the policy and the env (worlddp.policy.grasp):
                        # null: on for method=worlddp (the paper's WorldDP), off for the baselines; false: the
                        # "w/o GC" row (row=wo_gc)
grasp: {}             # its parameters, e.g. {reach: 0.03, max_steps: 10} (GraspCorrectionConfig's fields and defaults)
seed: 0
threads: 1
