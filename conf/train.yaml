# python recipes/train.py stage=oce data=DIR [oce=cube-single backbone=pixels ...] [hydra.run.dir=RUN resume=true]
defaults:
  - backbone: pixels
  - oce: cube-single
  - policy: dp40
  - _self_

stage: oce            # oce | dynamics | contact | policy | lewm | subgoals (baselines) | pixel_decoder (pictures)
data: ???             # a play dataset directory
rendition: 64px-fast  # stage=oce: which rendition's features to train on
slots: null           # stage=dynamics|contact|policy: the slot cache (DIR/slots/NAME, written by recipes/encode.py)
batch_size: 32        # paper: 64
resume: false         # continue the run in hydra.run.dir from its last.pt
threads: 1            # torch threads; 2 on an otherwise idle 2-core machine (big matmuls), 1 beside workers

train:
  steps: 2000
  lr: 1.0e-3          # one-cycle cosine, 1e-3 -> 1e-6 (paper)
  final_lr: 1.0e-6
  weight_decay: 0.0
  warmup_fraction: 0.1
  grad_clip: 1.0
  ckpt_every: 250
  log_every: 10
  eval_every: 250
  seed: 0
  bf16: false         # bfloat16 autocast of the forward pass
  device: cpu         # cpu | cuda (torchrun: one GPU per rank, NCCL); the replay buffers stay on the CPU

loss:
  tversky_weight: 1.0   # the paper's lambda_oce
  ce_weight: 1.0        # not in the paper: keeps the background slot from collapsing (0 = paper's loss)

dynamics:               # CDiT over slots (paper: depth 12, 4 heads, MLP ratio 2); hidden = slot dim
  depth: 12
  heads: 4
  mlp_ratio: 2.0
  n_frames: 5           # frames per training window (4 context + the predicted one)
  window: 100           # ... at random increasing steps inside this many
  stride: null          # or every `stride` steps (DINO-WM's fixed chunks of 25 steps)
  hidden: null          # null: the slot dim (paper); a width of its own for small tokens (entity states)
  action_replay: null   # a dataset of play's actions replayed from other starts (recipes/collect.py oracle=replay),
                        # encoded like `slots` (recipes/encode.py like=): its windows join play's in every batch
  action_replay_fraction: 0.5  # ... as this fraction of each batch
  action_encoder_from: null  # a stage=dynamics run on the same cache: start from its action encoder, frozen, and
                        # train only a CDiT of this run's seed (an ensemble member: recipes/evaluate.py ensemble_runs=)

action_encoder:         # paper: 5 -> 256, depth 3, 4 heads -> 32
  hidden: 256
  depth: 3
  heads: 4
  latent_dim: 32

contact:                # paper: Linear -> SiLU -> Linear, one logit per object
  input: slots          # slots (flattened) | reconstruction (mean of the OCE decoder's patch features)
  hidden: 256

lewm:                   # stage=lewm (baseline): LeWM's Cube-Single model; trains on `rendition`'s pixels
  image_size: 224
  patch_size: 14
  embed_dim: 192
  encoder_depth: 12     # ViT-tiny
  encoder_heads: 3
  projector_hidden: 2048
  predictor_depth: 6
  predictor_heads: 16
  mlp_ratio: 4.0
  history: 3            # frames of context; windows are history + 1 frames
  stride: 25            # env steps between frames = the action chunk (WorldDP appendix)
  sigreg_weight: 0.09
  sigreg_projections: 1024
  sigreg_knots: 17

pixel_decoder:          # stage=pixel_decoder: states of a slot / patch cache -> its rendition's images
  patch_size: 8         # pixels per query side (the image size of the rendition must be a multiple)
  hidden: 128
  depth: 2
  heads: 4

subgoals:               # stage=subgoals (HECRL* baseline): diffusion over the N slots of a subgoal frame
  spacing: 40           # the subgoal is this many steps ahead (one DP40 chunk)
  goal_horizon: 200     # goals 1..this many steps ahead
  hidden: 256
  depth: 8
  heads: 4
  dropout: 0.1
  train_steps: 100
  inference_steps: 10
  ema_decay: 0.9999

logger:
  backend: csv          # csv | wandb | none
  mode: offline         # wandb mode; online only when asked

hydra:
  output_subdir: null   # the run's config is saved once its inputs were checked (worlddp.train.trainer.save_run_config)
