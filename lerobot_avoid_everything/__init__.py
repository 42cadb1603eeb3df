"""Avoid Everything (Fishman et al., CoRL 2024) as LeRobot software.

Layers (lower never import higher; README "Architecture", checked by tests/test_layers.py): `robot`, `geometry`
and `contract` (plain torch/numpy); `collision` and `task`; `scenes` and `expert`; `policy`, `sim` and `data`;
`evaluation`, `finetune` and `real`. Importing this package is cheap and needs no optional dependency (LeRobot
imports it in every CLI): subpackages are imported on first use.
"""

import os as _os
import sys as _sys

# MuJoCo chooses its OpenGL backend once, when it is first imported; its default (GLFW) needs a display and
# fails at the first render on a headless machine (`gladLoadGL error`). Choose offscreen EGL there, unless the
# user chose a backend or MuJoCo is already loaded.
if (
    _sys.platform.startswith("linux")
    and "MUJOCO_GL" not in _os.environ
    and not _os.environ.get("DISPLAY")
    and not _os.environ.get("WAYLAND_DISPLAY")
    and "mujoco" not in _sys.modules
):
    _os.environ["MUJOCO_GL"] = "egl"

__version__ = "0.1.0"
