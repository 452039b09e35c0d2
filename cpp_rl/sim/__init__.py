"""The simulation of record: MuJoCo flex sponge, coacd hulls, dm-control composer task."""

import os

# Headless machines (CI, clusters) have no display for GLFW: render through EGL unless the user
# chose a backend (MUJOCO_GL=osmesa for software rendering).
if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
    os.environ["MUJOCO_GL"] = "egl"
