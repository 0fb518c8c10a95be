"""Pictures a person would rather look at than numbers: frames with entity masks overlaid."""

from __future__ import annotations

import numpy as np
from PIL import Image, ImageDraw

# One colour per entity slot: robot, background, then up to five objects.
ENTITY_PALETTE = np.array(
    [
        [148, 0, 211],  # robot: violet
        [40, 40, 40],  # background: dark grey
        [230, 25, 75],  # object 0
        [60, 180, 75],  # object 1
        [0, 130, 200],  # object 2
        [245, 130, 48],  # object 3
        [255, 225, 25],  # object 4
    ],
    dtype=np.float32,
)


def overlay_labels(rgb: np.ndarray, labels: np.ndarray, alpha: float = 0.55) -> np.ndarray:
    """(H, W, 3) uint8 frame with (H, W) entity ids blended in as colours (background left as is)."""
    colours = ENTITY_PALETTE[labels]
    weight = np.where(labels[..., None] == 1, 0.0, alpha)
    return (rgb * (1 - weight) + colours * weight).clip(0, 255).astype(np.uint8)


def task_sheet(
    title: str,
    start: np.ndarray,
    goal: np.ndarray,
    start_labels: np.ndarray,
    goal_labels: np.ndarray,
    entities: tuple[str, ...],
    scale: int = 1,
) -> Image.Image:
    """Four panels (start, goal, start masks, goal masks) above a colour legend of the entities."""
    panels = [start, goal, overlay_labels(start, start_labels), overlay_labels(goal, goal_labels)]
    captions = ["start", "goal", "start: entity masks", "goal: entity masks"]
    size = start.shape[0] * scale
    pad, text_h = 8, 16
    legend_h = text_h * ((len(entities) + 3) // 4) + pad
    sheet = Image.new("RGB", (4 * size + 5 * pad, size + 3 * text_h + legend_h + 2 * pad), "white")
    draw = ImageDraw.Draw(sheet)
    draw.text((pad, 2), title, fill="black")
    for i, (panel, caption) in enumerate(zip(panels, captions)):
        x = pad + i * (size + pad)
        sheet.paste(Image.fromarray(panel).resize((size, size), Image.NEAREST), (x, text_h + pad))
        draw.text((x, text_h + pad + size + 2), caption, fill="black")
    y0 = 2 * text_h + 2 * pad + size + 4
    for i, name in enumerate(entities):
        x, y = pad + (i % 4) * (size + pad), y0 + (i // 4) * text_h
        draw.rectangle([x, y + 2, x + 10, y + 12], fill=tuple(int(c) for c in ENTITY_PALETTE[i]))
        draw.text((x + 14, y), name, fill="black")
    return sheet
