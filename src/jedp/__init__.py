"""jedp: JEDP-RL for tendon-driven deformable endoscopes in moving, compliant anatomy (MuJoCo + SB3)."""

import os

# Headless by default: MuJoCo reads MUJOCO_GL when `mujoco` is first imported, and without a display
# GLFW would abort the process. EGL runs through software Mesa where no GPU exists; OSMesa also works.
# (If mujoco was imported before jedp, this is too late; rendering then raises a clear error.)
if not os.environ.get("DISPLAY"):
    os.environ.setdefault("MUJOCO_GL", "egl")

from jedp.envs.registration import ENV_IDS, register_envs

__version__ = "0.1.0"

register_envs()

__all__ = ["ENV_IDS", "__version__", "register_envs"]
