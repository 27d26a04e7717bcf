"""MuJoCo MJX imported without the notices its optional parts print, and brax's maintenance warning filtered:
neither concerns a user of these tasks. `envs_mjx/__init__.py` imports this first, so every path to MJX
(the tasks, the probe envs, the commands) goes through it.
"""

from __future__ import annotations

import contextlib
import io
import warnings

# mujoco.mjx prints (not warns) "Failed to import warp: ..." and "Failed to import mujoco_warp: ..." when the
# optional NVIDIA Warp backend is not installed; the tasks never use it. Any other line it prints is kept.
_NOTICES = ("Failed to import warp:", "Failed to import mujoco_warp:")

# brax.io.mjcf.load warns on every model it loads that brax's own pipelines are unmaintained; the tasks use
# brax's env API on MJX's physics, the engine that warning points to.
warnings.filterwarnings("ignore", message="Brax System, piplines and environments are not actively being maintained",
                        category=UserWarning)

_printed = io.StringIO()
with contextlib.redirect_stdout(_printed):
  import mujoco.mjx  # noqa: E402,F401
for _line in _printed.getvalue().splitlines():
  if not _line.startswith(_NOTICES):
    print(_line)
