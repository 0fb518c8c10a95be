"""Whether a world model moves the scene's slides with the arm that moves them: on held-out play moves of
``gap`` steps in which the drawer or the window really slides more than 5 cm, the slide's move and the end
effector's distance from the slide's handle at the move's end, as played and as the world model predicts
them from the move's first frame and its real latent action; beside them, the moves it predicts to slide
more than 5 cm where the slide really stays within 1 cm (phantom pulls), and their handle distance.

    python benchmarks/pull_coupling.py --dynamics RUN/dynamics [--gaps 33 16] [--batches 64]

Entity-state track, scene tasks only (the entity tokens read back in metres). A pull the model ties to
the arm ends with the imagined end effector about as near the handle as the real one.
"""

from __future__ import annotations

import argparse
import statistics

import torch
from timing import print_table

import worlddp  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from worlddp.data.dataset import PlayData
from worlddp.data.entity_states import task_layout
from worlddp.data.slots import open_slots
from worlddp.data.windows import fixed_batches, window_moves
from worlddp.envs import get_task
from worlddp.envs.entities import slide_objects
from worlddp.eval.phantoms import CARRIED, phantom
from worlddp.modules.oce import SLOTS
from worlddp.planning.cost import FIRST_OBJECT_SLOT
from worlddp.planning.grasp_goal import ROBOT_SLOT
from worlddp.runs.loaders import load_world_model

BATCH = 64


def one_moves(wm, data: PlayData, gap: int, batches: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(start, real end, predicted end) raw entity features (W, E, 9) of ``batches`` x 64 held-out moves of
    ``gap`` steps, each predicted from its first frame alone with its real latent action."""
    windows = fixed_batches(data.dynamics_windows(BATCH, data.held_out_split, 2, stride=gap), seed=5, count=batches)
    starts, ends, predicted = [], [], []
    with torch.no_grad():
        for window in windows:
            tokens = window[SLOTS].float()  # (B, 2, E, 9)
            latents, gaps = window_moves(wm.model, window)  # (B, 1, A), (B, 1)
            rolled = wm.model.dynamics.rollout(tokens[:, :1], latents, gaps, 1)[:, 0]  # (B, E, 9)
            starts.append(tokens[:, 0])
            ends.append(tokens[:, 1])
            predicted.append(rolled)
    to_world = wm.state_encoder.features
    return tuple(to_world(torch.cat(x)) for x in (starts, ends, predicted))


def handle_gap(raw: torch.Tensor, layout, index: int) -> torch.Tensor:
    """(W,) the end effector's distance (m) from object ``index``'s reach point (a slide's handle)."""
    return (raw[:, ROBOT_SLOT, :3] - layout.reach_points(raw)[:, index]).norm(dim=-1)


def cm(values: torch.Tensor) -> str:
    return "-" if len(values) == 0 else f"{statistics.median(values.tolist()) * 100:.1f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dynamics", required=True, help="a stage=dynamics run on a scene entity-state cache")
    parser.add_argument("--gaps", type=int, nargs="+", default=[33, 16], help="env steps of one move")
    parser.add_argument("--batches", type=int, default=64, help="batches of 64 held-out moves per gap")
    args = parser.parse_args()
    torch.set_num_threads(1)
    wm = load_world_model(args.dynamics)
    spec = get_task(wm.task)
    if not (spec.is_scene and hasattr(wm.state_encoder, "features")):
        raise SystemExit(f"{args.dynamics}: this diagnostic reads a scene task's entity tokens, not {wm.task}'s states")
    data = PlayData(wm.data)
    data.join(open_slots(wm.data, wm.slots))
    layout = task_layout(wm.task)
    rows = []
    for gap in args.gaps:
        start, end, predicted = one_moves(wm, data, gap, args.batches)
        for index in slide_objects(spec.objects):
            name = spec.objects[index]
            column = FIRST_OBJECT_SLOT + index  # the slide's token; its first feature is its position (m)
            real = (end[:, column, 0] - start[:, column, 0]).abs()  # (W,)
            imagined = (predicted[:, column, 0] - start[:, column, 0]).abs()
            slid, phantoms = real > CARRIED, phantom(imagined, real)  # the thresholds of phantom carries
            rows.append(
                [
                    gap,
                    name,
                    f"{int(slid.sum())} / {len(real)}",
                    cm(real[slid]),
                    cm(imagined[slid]),
                    cm(handle_gap(end[slid], layout, index)),
                    cm(handle_gap(predicted[slid], layout, index)),
                    int(phantoms.sum()),
                    cm(handle_gap(predicted[phantoms], layout, index)),
                ]
            )
    print(f"{wm.task}, held-out moves of {args.dynamics}'s play data ({data.root})")
    print_table(
        [
            "gap",
            "slide",
            "moves sliding > 5 cm",
            "real slide (cm)",
            "predicted slide (cm)",
            "real handle gap at the end (cm)",
            "predicted handle gap (cm)",
            "phantom slides",
            "their predicted handle gap (cm)",
        ],
        rows,
    )


if __name__ == "__main__":
    main()
