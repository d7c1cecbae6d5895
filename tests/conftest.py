"""Shared fixtures: a few envs built once per test module, and helpers to drive them.

Every test resets the env it takes from a fixture before using it, so tests stay independent while the
models are compiled only a few times per module.
"""

from __future__ import annotations

import os

# MuJoCo picks its OpenGL backend when `mujoco` is first imported, not when a renderer is created, so the
# headless default that `import jedp` sets must be in place before anything imports mujoco.
if not os.environ.get("DISPLAY"):
    os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import jedp  # noqa: F401  (registers JEDP/Stomach-v0 and JEDP/Vessel-v0)
from jedp.envs.endoscope_env import ACTION_LIMIT

STOMACH = "JEDP/Stomach-v0"
VESSEL = "JEDP/Vessel-v0"


@pytest.fixture
def mujoco_warnings():
    """Collect MuJoCo's warnings instead of printing them and appending them to MUJOCO_LOG.TXT in the
    working directory (which would be the repository)."""
    seen: list[str] = []
    previous = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(seen.append)
    yield seen
    mujoco.set_mju_user_warning(previous)


@pytest.fixture(scope="session")
def gl_available() -> bool:
    """Whether an offscreen OpenGL context can be created here (EGL/OSMesa)."""
    try:
        model = mujoco.MjModel.from_xml_string("<mujoco><worldbody><geom size='0.1'/></worldbody></mujoco>")
        with mujoco.Renderer(model, height=8, width=8) as renderer:
            renderer.update_scene(mujoco.MjData(model))
            renderer.render()
    except Exception:
        return False
    return True


def make(env_id: str = STOMACH, **kwargs):
    """A registered env, unwrapped (no time limit: the tests step it as long as they need)."""
    return gym.make(env_id, **kwargs).unwrapped


@pytest.fixture(scope="module")
def stomach_still():
    """Stomach with peristalsis off: a motionless anatomy for clean kinematic tests."""
    env = make(STOMACH, peristalsis_scale=0.0)
    yield env
    env.close()


@pytest.fixture(scope="module")
def stomach():
    """Stomach with the default peristalsis."""
    env = make(STOMACH)
    yield env
    env.close()


@pytest.fixture(scope="module")
def vessel():
    env = make(VESSEL)
    yield env
    env.close()


def action(**parts: float) -> np.ndarray:
    """An action from named parts, e.g. ``action(C1=0.4, M=0.4)``."""
    names = ("C1", "C2", "C3", "C4", "M")
    unknown = set(parts) - set(names)
    if unknown:
        raise KeyError(f"unknown action parts {unknown}")
    return np.array([parts.get(n, 0.0) for n in names], np.float32)


def run(env, act: np.ndarray, n: int) -> np.ndarray:
    """Step ``n`` times with the same action; return the last observation."""
    obs = None
    for _ in range(n):
        obs, *_ = env.step(act)
    return obs


def settle(env, n: int = 15) -> np.ndarray:
    """Hold the current command (zero action) for ``n`` steps and return the last observation."""
    return run(env, np.zeros(5, np.float32), n)


def full_action(sign: np.ndarray) -> np.ndarray:
    return (ACTION_LIMIT * np.sign(sign)).astype(np.float32)
