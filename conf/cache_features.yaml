# python recipes/cache_features.py data=DIR [rendition=64px-fast backbone=pixels]
defaults:
  - backbone: pixels
  - _self_
data: ???
rendition: 64px-fast
batch_size: 200
device: cpu         # where the backbone runs (cuda for DINOv2 at scale)
