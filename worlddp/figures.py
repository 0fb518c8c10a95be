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


def frame_grid(
    pixels: np.ndarray, labels: np.ndarray, captions: list[str], columns: int = 8, scale: int = 1
) -> Image.Image:
    """Frames (N, 3, H, W) above their entity masks (N, H, W), ``columns`` pairs per row."""
    count, size = len(pixels), pixels.shape[-1] * scale
    rows = (count + columns - 1) // columns
    pad, text_h = 4, 12
    cell_h = 2 * size + text_h + pad
    sheet = Image.new("RGB", (columns * (size + pad) + pad, rows * cell_h + pad), "white")
    draw = ImageDraw.Draw(sheet)
    for i in range(count):
        x, y = pad + (i % columns) * (size + pad), pad + (i // columns) * cell_h
        rgb = pixels[i].transpose(1, 2, 0)
        for j, panel in enumerate((rgb, overlay_labels(rgb, labels[i], alpha=0.8))):
            sheet.paste(Image.fromarray(panel).resize((size, size), Image.NEAREST), (x, y + j * size))
        draw.text((x, y + 2 * size), captions[i], fill="black")
    return sheet


def bar_chart(title: str, names: list[str], values: list[float], width: int = 480) -> Image.Image:
    """A horizontal bar chart of fractions in [0, 1] (e.g. how often each object is touched)."""
    bar_h, pad, label_w = 18, 6, 90
    sheet = Image.new("RGB", (width, (len(names) + 1) * (bar_h + pad) + pad), "white")
    draw = ImageDraw.Draw(sheet)
    draw.text((pad, pad), title, fill="black")
    longest = max(max(values), 1e-9)
    for i, (name, value) in enumerate(zip(names, values)):
        y = pad + (i + 1) * (bar_h + pad)
        length = int((width - label_w - 80) * value / longest)
        draw.text((pad, y + 3), name, fill="black")
        colour = ENTITY_PALETTE[2 + i % (len(ENTITY_PALETTE) - 2)]  # the object colours, cycled for many bars
        draw.rectangle([label_w, y, label_w + length, y + bar_h], fill=tuple(int(c) for c in colour))
        draw.text((label_w + length + 6, y + 3), f"{100 * value:.1f} %", fill="black")
    return sheet


def mask_comparison(
    pixels: np.ndarray, predicted: np.ndarray, truth: np.ndarray, entities: tuple[str, ...], scale: int = 3
) -> Image.Image:
    """Rows of (image | predicted masks | ground truth) for (N, 3, H, W) frames and (N, h, w) label maps
    at patch resolution (upsampled to the image)."""
    count, size = len(pixels), pixels.shape[-1] * scale
    pad, text_h = 4, 14
    sheet = Image.new("RGB", (3 * (size + pad) + pad, text_h + count * (size + pad) + pad + text_h), "white")
    draw = ImageDraw.Draw(sheet)
    for j, title in enumerate(("image", "predicted masks", "ground truth")):
        draw.text((pad + j * (size + pad), 1), title, fill="black")
    for i in range(count):
        y = text_h + i * (size + pad)
        rgb = pixels[i].transpose(1, 2, 0)
        panels = [rgb]
        for labels in (predicted[i], truth[i]):
            full = np.kron(
                labels, np.ones((rgb.shape[0] // labels.shape[0], rgb.shape[1] // labels.shape[1]), dtype=labels.dtype)
            )
            panels.append(overlay_labels(rgb, full, alpha=0.7))
        for j, panel in enumerate(panels):
            sheet.paste(Image.fromarray(panel).resize((size, size), Image.NEAREST), (pad + j * (size + pad), y))
    legend = ", ".join(f"{name}" for name in entities)
    draw.text((pad, sheet.height - text_h), f"entities (colours as in show_task): {legend}", fill="black")
    return sheet


def rollout_sheet(
    pixels: np.ndarray, predicted: np.ndarray, scale: int = 3, decoded: np.ndarray | None = None
) -> Image.Image:
    """Rows of open-loop rollouts: the ground-truth frames (R, T, 3, H, W) above the masks decoded from the
    predicted slots (R, T, h, w) at the patch grid, overlaid on the same frames, and, with ``decoded``
    (R, T, 3, H, W), the pixel decoder's images of the predicted slots below them."""
    rows, steps, size = pixels.shape[0], pixels.shape[1], pixels.shape[-1] * scale
    pad, text_h, panels = 4, 14, 2 if decoded is None else 3
    sheet = Image.new("RGB", (steps * (size + pad) + pad, text_h + rows * panels * (size + pad)), "white")
    draw = ImageDraw.Draw(sheet)
    for t in range(steps):
        draw.text((pad + t * (size + pad), 1), f"step {t + 1}", fill="black")
    for r in range(rows):
        y = text_h + r * panels * (size + pad)
        for t in range(steps):
            rgb = pixels[r, t].transpose(1, 2, 0)
            labels = predicted[r, t]
            full = np.kron(
                labels, np.ones((rgb.shape[0] // labels.shape[0], rgb.shape[1] // labels.shape[1]), dtype=labels.dtype)
            )
            x = pad + t * (size + pad)
            sheet.paste(Image.fromarray(rgb).resize((size, size), Image.NEAREST), (x, y))
            sheet.paste(
                Image.fromarray(overlay_labels(rgb, full, alpha=0.7)).resize((size, size), Image.NEAREST),
                (x, y + size + pad),
            )
            if decoded is not None:
                image = Image.fromarray(decoded[r, t].transpose(1, 2, 0)).resize((size, size), Image.NEAREST)
                sheet.paste(image, (x, y + 2 * (size + pad)))
    return sheet


def plan_sheet(
    start: np.ndarray, goal: np.ndarray, labels: np.ndarray, captions: list[str], scale: int = 3
) -> Image.Image:
    """A plan at a glance: the start and goal images (3, H, W) above the entity maps (K, h, w) decoded from
    the start slots, each subgoal and the goal slots (K = T + 2 columns, captioned)."""
    size, pad, text_h = start.shape[-1] * scale, 4, 14
    columns = len(labels)
    sheet = Image.new("RGB", (columns * (size + pad) + pad, text_h + 2 * (size + pad) + pad), "white")
    draw = ImageDraw.Draw(sheet)
    for k, caption in enumerate(captions):
        draw.text((pad + k * (size + pad), 1), caption, fill="black")
    for k, image in ((0, start), (columns - 1, goal)):
        sheet.paste(
            Image.fromarray(image.transpose(1, 2, 0)).resize((size, size), Image.NEAREST),
            (pad + k * (size + pad), text_h),
        )
    for k in range(columns):
        colours = ENTITY_PALETTE[labels[k]].astype(np.uint8)
        sheet.paste(
            Image.fromarray(colours).resize((size, size), Image.NEAREST), (pad + k * (size + pad), text_h + size + pad)
        )
    return sheet


def save_episode_video(episode, path, decode_subgoal=None, scale: int = 2, every: int = 2, subgoal_images=None) -> None:
    """An animated GIF of an episode (a tensordict of T steps with ``pixels`` and ``goal_pixels``): the
    camera beside the goal and, when the policy has one and ``decode_subgoal`` maps slots to entity maps,
    the current subgoal as masks, and as an image when ``subgoal_images`` (a pixel decoder's ``images``)
    is given. Every ``every``-th step, ``scale`` times the render size."""
    pixels = episode.get("pixels")[::every].numpy()  # (T', 3, H, W)
    goal = episode.get("goal_pixels")[::every].numpy()
    panels = [pixels, goal]
    subgoal = episode.get(("hl", "subgoal"), None)
    if subgoal is not None and decode_subgoal is not None:
        labels = decode_subgoal(subgoal[::every])  # (T', g, g)
        maps = ENTITY_PALETTE[labels].astype(np.uint8).transpose(0, 3, 1, 2)  # (T', 3, g, g)
        size = pixels.shape[-1]
        panels.append(np.kron(maps, np.ones((1, 1, size // maps.shape[-2], size // maps.shape[-1]), dtype=np.uint8)))
    if subgoal is not None and subgoal_images is not None:
        panels.append(subgoal_images(subgoal[::every]).numpy())  # (T', 3, H, W)
    frames = []
    for t in range(len(pixels)):
        row = np.concatenate([panel[t] for panel in panels], axis=-1).transpose(1, 2, 0)  # (H, k W, 3)
        image = Image.fromarray(row).resize((row.shape[1] * scale, row.shape[0] * scale), Image.NEAREST)
        ImageDraw.Draw(image).text((2, 2), f"t={t * every}", fill="white")
        frames.append(image)
    frames[0].save(path, save_all=True, append_images=frames[1:], duration=80, loop=0)


def line_chart(
    title: str, series: dict[str, tuple[list[float], list[float]]], width: int = 420, height: int = 240
) -> Image.Image:
    """Learning curves: ``{name: (steps, values)}`` on shared axes, one colour per series, min/max labelled."""
    pad, label_h = 36, 14
    sheet = Image.new("RGB", (width, height + label_h * (len(series) + 1)), "white")
    draw = ImageDraw.Draw(sheet)
    draw.text((pad, 2), title, fill="black")
    points = [(x, y) for xs, ys in series.values() for x, y in zip(xs, ys)]
    if not points:
        return sheet
    x0, x1 = min(p[0] for p in points), max(p[0] for p in points)
    y0, y1 = min(p[1] for p in points), max(p[1] for p in points)
    x1, y1 = (x1 if x1 > x0 else x0 + 1), (y1 if y1 > y0 else y0 + 1e-9)
    box = (pad, label_h + 4, width - 10, height - 4)
    draw.rectangle(box, outline="grey")
    draw.text((2, box[1]), f"{y1:.3g}", fill="black")
    draw.text((2, box[3] - 10), f"{y0:.3g}", fill="black")
    draw.text((box[2] - 40, box[3] + 2), f"{x1:.0f}", fill="black")
    scale = lambda x, y: (  # noqa: E731
        box[0] + (x - x0) / (x1 - x0) * (box[2] - box[0]),
        box[3] - (y - y0) / (y1 - y0) * (box[3] - box[1]),
    )  # noqa: E731
    for k, (name, (xs, ys)) in enumerate(series.items()):
        colour = tuple(int(c) for c in ENTITY_PALETTE[(k + 2) % len(ENTITY_PALETTE)])
        line = [scale(x, y) for x, y in zip(xs, ys)]
        if len(line) > 1:
            draw.line(line, fill=colour, width=2)
        for x, y in line:
            draw.ellipse((x - 2, y - 2, x + 2, y + 2), fill=colour)
        draw.text((pad, height + k * label_h + 2), f"{name}: last {ys[-1]:.3f}" if ys else name, fill=colour)
    return sheet


def depth_image(depth: np.ndarray, far: float | None = None) -> np.ndarray:
    """(H, W) metres -> (H, W, 3) uint8 grey, near bright (0 .. ``far``, default the view's largest depth)."""
    far = float(depth.max()) if far is None else far
    grey = (255 * (1 - np.clip(depth / max(far, 1e-6), 0, 1))).astype(np.uint8)
    return np.repeat(grey[..., None], 3, axis=-1)


def panel_sheet(title: str, rows: list[list[tuple[np.ndarray, str]]], size: int = 160) -> Image.Image:
    """Rows of captioned (H, W, 3) uint8 panels, each shown at ``size`` pixels; a None panel is left blank."""
    pad, text_h = 6, 14
    columns = max(len(row) for row in rows)
    sheet = Image.new("RGB", (columns * (size + pad) + pad, text_h + len(rows) * (size + text_h + pad) + pad), "white")
    draw = ImageDraw.Draw(sheet)
    draw.text((pad, 2), title, fill="black")
    for r, row in enumerate(rows):
        for c, (panel, caption) in enumerate(row):
            x, y = pad + c * (size + pad), text_h + pad + r * (size + text_h + pad)
            if panel is not None:
                sheet.paste(Image.fromarray(panel).resize((size, size), Image.NEAREST), (x, y))
            draw.text((x, y + size + 1), caption, fill="black")
    return sheet
