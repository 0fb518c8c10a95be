# python recipes/render.py data=DIR [image_size=224 look=faithful workers=2]
# Replays the stored states into DIR/renditions/<image_size>px-<look>/ (resumable; never overwrites).
data: ???
image_size: 224
look: faithful       # faithful (shadows, 4x MSAA) or fast (neither; ~4x cheaper on a CPU)
workers: 1
