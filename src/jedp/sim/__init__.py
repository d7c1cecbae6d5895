"""Physics: the tendon-driven endoscope and the anatomies it moves in, built with MjSpec."""

from jedp.sim.anatomy import Anatomy, GreenZone, Stomach, StomachConfig, Vessel, VesselConfig
from jedp.sim.physics import EndoscopePhysics, PhysicsState, SimConfig
from jedp.sim.robot import RobotConfig
from jedp.sim.walls import TissueConfig

__all__ = [
    "Anatomy",
    "EndoscopePhysics",
    "GreenZone",
    "PhysicsState",
    "RobotConfig",
    "SimConfig",
    "Stomach",
    "StomachConfig",
    "TissueConfig",
    "Vessel",
    "VesselConfig",
]
