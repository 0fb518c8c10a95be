# python recipes/encode.py data=DIR run=OCE_RUN_DIR
data: ???
run: ???          # the hydra run directory of a finished `recipes/train.py stage=oce`
batch_size: 256
