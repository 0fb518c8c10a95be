# Paper Table (scene-direct and scene-composite): 7 slots of dim 1024.
num_slots: 7
slot_dim: 1024
attention_dim: 128    # "Slot Corrector hidden dim"
iterations: 3
decoder_layers: 3
decoder_hidden: 384
mlp_ratio: 4
