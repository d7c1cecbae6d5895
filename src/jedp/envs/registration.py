"""Register every anatomy of ``jedp.anatomies`` with Gymnasium (``import jedp`` does it)."""

from __future__ import annotations

import gymnasium as gym

from jedp.anatomies import ANATOMIES

ENTRY_POINT = "jedp.envs.endoscope_env:AnatomyEnv"


def register_envs() -> None:
    """Register each anatomy's env id (idempotent; call again after registering a new anatomy)."""
    for entry in ANATOMIES.values():
        if entry.env_id not in gym.registry:
            gym.register(
                id=entry.env_id,
                entry_point=ENTRY_POINT,
                max_episode_steps=entry.max_episode_steps,
                kwargs={"anatomy_name": entry.name},
            )


def env_ids() -> dict[str, str]:
    """Anatomy name -> env id, for every registered anatomy."""
    return {name: entry.env_id for name, entry in ANATOMIES.items()}


def check_env_id(env_id: str) -> str:
    """``env_id`` if it is registered, else a ``ValueError`` that lists the study's ids."""
    register_envs()
    if env_id not in gym.registry:
        raise ValueError(f"unknown env id {env_id!r}; registered: {', '.join(env_ids().values())}")
    return env_id
