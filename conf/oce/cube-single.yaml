# Paper Table (cube-single): 3 slots (robot, background, cube) of dim 64.
num_slots: 3
slot_dim: 64
attention_dim: 128    # "Slot Corrector hidden dim"
iterations: 3
decoder_layers: 3
decoder_hidden: 384
mlp_ratio: 4
