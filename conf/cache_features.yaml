# python recipes/cache_features.py data=DIR [rendition=64px-fast backbone=pixels]
defaults:
  - backbone: pixels
  - _self_
data: ???
rendition: 64px-fast
batch_size: 200
