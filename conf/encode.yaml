# python recipes/encode.py data=DIR run=OCE_RUN_DIR                       (slots of a trained OCE)
# python recipes/encode.py data=DIR states=patches rendition=64px-fast pool=4 backbone=pixels
#                                                                        (pooled patch features: DINO-WM, w/o OCE)
# python recipes/encode.py data=DIR states=entities                     (entity tokens from the state: no rendering)
defaults:
  - backbone: pixels
  - _self_
data: ???
states: slots     # slots | patches | entities
run: null         # states=slots: the hydra run directory of a finished `recipes/train.py stage=oce`
rendition: 64px-fast  # states=patches: the rendition whose feature cache is pooled (recipes/cache_features.py)
pool: 4           # states=patches: average pool x pool blocks of the patch grid (1 = every patch, as DINO-WM)
batch_size: 256
device: cpu       # states=slots: where the OCE runs (cuda at scale)
like: null        # states=entities: another dataset's entity cache (DIR/slots/entities-...) whose normalisation
                  # and name to take (action-replay data for a world model trained on that cache)
