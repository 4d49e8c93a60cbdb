"""Shared test set-up: headless rendering and single-threaded torch for a small machine."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
