"""Gymnasium environments (registered in the ``JEDP/`` namespace on ``import jedp``)."""

from jedp.envs.endoscope_env import (
    ACTION_NAMES,
    OBS_NAMES,
    EndoscopeEnv,
    StomachEnv,
    VesselEnv,
    make_anatomy,
    make_anatomy_env,
)

__all__ = [
    "ACTION_NAMES",
    "OBS_NAMES",
    "EndoscopeEnv",
    "StomachEnv",
    "VesselEnv",
    "make_anatomy",
    "make_anatomy_env",
]
