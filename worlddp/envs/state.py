"""Plain-data descriptions of a scene: the full simulator state and the privileged object state.

Both are small numpy containers with JSON round trips, so that episode manifests, play data and the
success criteria all speak about the same things.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass
class SimState:
    """Everything needed to put the simulator back into a state: ``qpos``, ``qvel`` and, for the scene,
    the two button states (buttons are env state in OGBench: colours and drawer/window locks)."""

    qpos: np.ndarray
    qvel: np.ndarray
    button_states: np.ndarray | None = None

    def to_json(self) -> dict[str, Any]:
        out = {"qpos": self.qpos.tolist(), "qvel": self.qvel.tolist()}
        if self.button_states is not None:
            out["button_states"] = self.button_states.astype(int).tolist()
        return out

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> SimState:
        buttons = data.get("button_states")
        return cls(
            qpos=np.asarray(data["qpos"], dtype=np.float64),
            qvel=np.asarray(data["qvel"], dtype=np.float64),
            button_states=None if buttons is None else np.asarray(buttons, dtype=np.int64),
        )


@dataclass
class ObjectState:
    """Privileged state of the manipulable objects, the quantities the success criteria are judged on.

    ``cube_pos`` is (num_cubes, 3) in metres. Scene tasks also carry ``button_states`` (2,) in {0, 1},
    and the slide joint positions ``drawer_pos`` (closed 0, open -0.16) and ``window_pos`` (closed 0,
    open 0.2); their handles move with the joints, so handle distances are joint differences.
    """

    cube_pos: np.ndarray
    button_states: np.ndarray | None = None
    drawer_pos: float | None = None
    window_pos: float | None = None

    @property
    def is_scene(self) -> bool:
        return self.button_states is not None
