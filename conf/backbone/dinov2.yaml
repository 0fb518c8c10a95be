# DINOv2 ViT-S/14 (the paper's), from a local file: the official dinov2_vits14_pretrain.pth or a
# folder saved by transformers' Dinov2Model.save_pretrained. Image sides must be multiples of 14.
name: dinov2
patch_size: 14
weights: ???
