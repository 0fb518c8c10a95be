# python recipes/pipeline.py [experiment=tiny|paper-cube-single|paper-cube-triple|paper-scene] [dry_run=true]
# Runs every stage of WorldDP into one directory (hydra.run.dir); a stage whose outputs exist for the
# same resolved settings is skipped, so an interrupted pipeline resumes where it stopped.
defaults:
  - experiment: tiny
  - _self_

dry_run: false        # build every model at full size, print parameter counts and planned steps, check, exit
python: null          # the interpreter for the stages (null: this one)
device: cpu           # cpu | cuda: where the stages' models run (training, features, encoding, evaluation)
launch: exec          # exec: each stage in a fresh interpreter; forkserver: forks of one that imported the
#                       recipes once (saves ~6 s per stage on a 2-core CPU: for the micro experiments' toy stages)
