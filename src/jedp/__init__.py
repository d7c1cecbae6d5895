"""jedp: JEDP-RL for tendon-driven deformable endoscopes in moving, compliant anatomy (MuJoCo + SB3)."""

import os
import warnings

# Headless by default: MuJoCo reads MUJOCO_GL when `mujoco` is first imported, and without a display
# GLFW would abort the process. EGL runs through software Mesa where no GPU exists; OSMesa also works.
# (If mujoco was imported before jedp, this is too late; rendering then raises a clear error.)
if not os.environ.get("DISPLAY"):
    os.environ.setdefault("MUJOCO_GL", "egl")

__version__ = "0.1.0"

from jedp.envs.registration import env_ids, register_envs  # after the GL default above

# Gymnasium warns on every make of a v0 id once a v1 exists; the study runs v0 on purpose (v1 is not yet its
# default). Set after importing gymnasium, whose logger puts its own DeprecationWarning filter first.
warnings.filterwarnings("ignore", message=r".*JEDP/.*-v0 is out of date", category=DeprecationWarning)

register_envs()

__all__ = ["__version__", "env_ids", "register_envs"]
