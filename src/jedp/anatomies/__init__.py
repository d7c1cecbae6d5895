"""Anatomies: one module per anatomy (geometry, wall motion, green zones, env id, episode length, insertion
range, target lists, hyperparameter entry), gathered in one registry.

To add an anatomy: write a module like ``stomach.py`` (an ``Anatomy`` subclass plus one
``register_anatomy(AnatomyEntry(...))`` call) and import it below, or register it from your own code and
call ``jedp.envs.register_envs()``.
"""

from jedp.anatomies import stomach, stomach_v1, stomach_v2, vessel, vessel_v1, vessel_v2  # noqa: F401  (each module registers itself)
from jedp.anatomies.registry import ANATOMIES, AnatomyEntry, anatomy_of_env, get_anatomy, register_anatomy
from jedp.anatomies.stomach import Stomach, StomachConfig
from jedp.anatomies.stomach_v1 import StomachV1, StomachV1Config
from jedp.anatomies.stomach_v2 import StomachV2
from jedp.anatomies.vessel import Vessel, VesselConfig
from jedp.anatomies.vessel_v1 import VesselV1, VesselV1Config
from jedp.anatomies.vessel_v2 import VesselV2, VesselV2Config

__all__ = [
    "ANATOMIES",
    "AnatomyEntry",
    "Stomach",
    "StomachConfig",
    "StomachV1",
    "StomachV1Config",
    "StomachV2",
    "Vessel",
    "VesselConfig",
    "VesselV1",
    "VesselV1Config",
    "VesselV2",
    "VesselV2Config",
    "anatomy_of_env",
    "get_anatomy",
    "register_anatomy",
]
