# python recipes/inspect_data.py data=DIR [rendition=64px-fast frames=16]
data: ???
rendition: null      # a rendition name (e.g. 64px-fast); null takes the first one found
frames: 16           # random frames in the picture grid
seed: 0
