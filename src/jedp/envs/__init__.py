"""Gymnasium environments (registered in the ``JEDP/`` namespace on ``import jedp``)."""

from jedp.envs.endoscope_env import AnatomyEnv, EndoscopeEnv
from jedp.envs.layout import ACTION_LIMIT, ACTION_NAMES, OBS_LAYOUT, ObservationLayout
from jedp.envs.registration import check_env_id, env_ids, register_envs

OBS_NAMES = OBS_LAYOUT.names

__all__ = [
    "ACTION_LIMIT",
    "ACTION_NAMES",
    "OBS_LAYOUT",
    "OBS_NAMES",
    "AnatomyEnv",
    "EndoscopeEnv",
    "ObservationLayout",
    "check_env_id",
    "env_ids",
    "register_envs",
]
