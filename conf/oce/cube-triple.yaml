# Paper Table (cube-triple): 5 slots (robot, background, 3 cubes) of dim 128.
num_slots: 5
slot_dim: 128
attention_dim: 128    # "Slot Corrector hidden dim"
iterations: 3
decoder_layers: 3
decoder_hidden: 384
mlp_ratio: 4
