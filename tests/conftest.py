import os

# Rendering tests use headless software EGL; set before mujoco is imported anywhere.
os.environ.setdefault("MUJOCO_GL", "egl")
