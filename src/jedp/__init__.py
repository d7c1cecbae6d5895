"""jedp: JEDP-RL for tendon-driven deformable endoscopes in moving, compliant anatomy (MuJoCo + SB3)."""

import os

# Headless by default: MuJoCo reads MUJOCO_GL when `mujoco` is first imported, and without a display
# GLFW would abort the process. EGL runs through software Mesa where no GPU exists; OSMesa also works.
# (If mujoco was imported before jedp, this is too late; rendering then raises a clear error.)
if not os.environ.get("DISPLAY"):
    os.environ.setdefault("MUJOCO_GL", "egl")

__version__ = "0.1.0"

from jedp.envs.registration import env_ids, register_envs

register_envs()

__all__ = ["__version__", "env_ids", "register_envs"]
