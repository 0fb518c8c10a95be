# Offline default: raw patch pixels + fixed sine-cosine position features (no weights).
name: pixels
patch_size: 4      # 64 px -> 16 x 16 patches; use 14 at 224 px for the DINOv2 grid
weights: null
