"""Physics: the tendon-driven endoscope and the anatomy base class, built with MjSpec.

Concrete anatomies (stomach, vessel) are one module each in ``jedp.anatomies``.
"""

from jedp.sim.anatomy import Anatomy, GreenZone
from jedp.sim.physics import EndoscopePhysics, PeriodEnd, PhysicsState, SimConfig
from jedp.sim.robot import RobotConfig
from jedp.sim.walls import TissueConfig

__all__ = [
    "Anatomy",
    "EndoscopePhysics",
    "GreenZone",
    "PeriodEnd",
    "PhysicsState",
    "RobotConfig",
    "SimConfig",
    "TissueConfig",
]
