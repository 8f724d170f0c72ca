"""The physics backend: MuJoCo kitchens with articulated appliances (dm_control composer), agents
as bodies, a low-level planner that executes intentional actions over physics substeps, symbolic
read-back from physics, and parity with the world kernel (see docs/physics.md)."""

from __future__ import annotations

import os

# Compiling and simulating needs no OpenGL: without a display, keep dm_control from probing for
# one (it warns at import). Set MUJOCO_GL=egl or osmesa yourself to render.
if not os.environ.get("DISPLAY"):
    os.environ.setdefault("MUJOCO_GL", "disable")
