# python recipes/inspect_data.py data=DIR [rendition=64px-fast frames=16]
data: ???
rendition: null      # a rendition name (e.g. 64px-fast); null takes the first one found
frames: 16           # random frames in the picture grid
seed: 0
move_gap: 33         # the share of moves of this many steps (the planner's) in which a cube moves ...
move_threshold: 0.05 # ... more than this many metres
