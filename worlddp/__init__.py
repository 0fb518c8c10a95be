"""worlddp: hierarchical world-model planning (WorldDP) for OGBench manipulation, built on TorchRL.

Importing the package selects MuJoCo's headless EGL backend unless the user already chose one
(``MUJOCO_GL``); this has to happen before ``mujoco`` is imported anywhere in the process.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

__version__ = "0.1.0"
