"""Shared fixtures. mjquad never renders, so dm_control is told not to probe OpenGL."""

import os

os.environ.setdefault("MUJOCO_GL", "disable")
