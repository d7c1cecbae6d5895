"""Register the study's environments with Gymnasium."""

from __future__ import annotations

import gymnasium as gym

ENV_IDS = {"stomach": "JEDP/Stomach-v0", "vessel": "JEDP/Vessel-v0"}
MAX_EPISODE_STEPS = {"JEDP/Stomach-v0": 100, "JEDP/Vessel-v0": 150}


def register_envs() -> None:
    for env_id, entry in (
        ("JEDP/Stomach-v0", "jedp.envs.endoscope_env:StomachEnv"),
        ("JEDP/Vessel-v0", "jedp.envs.endoscope_env:VesselEnv"),
    ):
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=entry, max_episode_steps=MAX_EPISODE_STEPS[env_id])


def anatomy_of(env_id: str) -> str:
    """``"stomach"`` or ``"vessel"`` for a registered id."""
    for name, eid in ENV_IDS.items():
        if eid == env_id:
            return name
    raise ValueError(f"unknown env id {env_id!r}; expected one of {sorted(ENV_IDS.values())}")


def check_env_id(env_id: str) -> str:
    """``env_id`` if it is registered, else a ``ValueError`` that lists the study's ids."""
    if env_id not in gym.registry:
        known = sorted(k for k in gym.registry if k.startswith("JEDP/"))
        raise ValueError(f"unknown env id {env_id!r}; registered: {', '.join(known)}")
    return env_id
