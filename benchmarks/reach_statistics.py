"""Where play data touches each object: over the frames in which the gripper touches it, the end effector's
offset from the object's reach point (``EntityLayout.reach_points``), the gripper closure and the yaw
modulo a half turn (in [0, pi) and in [-pi/2, pi/2), so that one of the two does not wrap), as quantiles.
Their medians are grasp-first's ``REACHES`` (``worlddp.planning.grasp_goal``).

    python benchmarks/reach_statistics.py DATA

DATA is a play dataset directory (``recipes/collect.py``; e.g. RUN/data of a state-scene-direct pipeline).
"""

from __future__ import annotations

import argparse
import math

import torch

from worlddp.data.dataset import PlayData
from worlddp.data.entity_states import stored_features, task_layout
from worlddp.envs import get_task, keys

QUANTILES = torch.tensor([0.1, 0.25, 0.5, 0.75, 0.9])


def _quantiles(values: torch.Tensor) -> str:
    return " ".join(f"{v:+.3f}" for v in values.float().quantile(QUANTILES).tolist())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("data")
    data = PlayData(parser.parse_args().data)
    layout = task_layout(data.task)
    rows = torch.arange(len(data))
    raw = stored_features(data, layout, rows)  # (R, E, 9) in metres
    contact = data.storage[rows][keys.CONTACT].bool()  # (R, O)
    offsets = raw[:, None, 0, :3] - layout.reach_points(raw)  # (R, O, 3)
    yaw = torch.remainder(torch.atan2(raw[:, 0, 3], raw[:, 0, 4]), math.pi)  # (R,) in [0, pi)
    centred = torch.where(yaw >= math.pi / 2, yaw - math.pi, yaw)  # (R,) in [-pi/2, pi/2)
    print(f"{data.root}: {len(data)} frames; quantiles {[round(q, 2) for q in QUANTILES.tolist()]}")
    for i, name in enumerate(get_task(data.task).objects):
        touching = contact[:, i]
        print(f"{name}: touched in {int(touching.sum())} frames ({float(touching.float().mean()):.1%})")
        for axis, column in zip("xyz", offsets[touching, i].unbind(-1)):
            print(f"  offset {axis} (m)   {_quantiles(column)}")
        print(f"  closure        {_quantiles(raw[touching, 0, 5])}")
        print(f"  yaw mod pi     {_quantiles(yaw[touching])}  |  {_quantiles(centred[touching])}")


if __name__ == "__main__":
    main()
