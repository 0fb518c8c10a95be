# The paper's goal-conditioned diffusion policy (DP40): depth 8, 4 heads, hidden 256, 40-step chunks.
horizon: 40           # 100 for DP100
hidden: 256
depth: 8
heads: 4
dropout: 0.3          # attention dropout (Chi et al.'s transformer configs)
train_steps: 100      # DDPM steps, squared-cosine schedule
inference_steps: 10   # DDIM steps at sampling time
ema_decay: 0.9999     # max EMA decay (warm-up power 0.75); the EMA weights sample in eval
imagined_goals: null  # a stage=dynamics run: a fraction of the goals are its predictions (not in the paper; README)
imagined_fraction: 0.5
init_from: null       # a stage=policy run on the same slot cache and of this shape: start from its weights
contact_focus: null   # object names, e.g. [button_0, button_1, drawer, window]: pairs straddling their contacts (not in the paper)
contact_focus_fraction: 0.5   # the share of each batch's pairs drawn that way
