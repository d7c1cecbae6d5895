"""Anatomies the endoscope navigates: geometry, wall mechanics and their time-varying motion.

World frame (mm in docs, m in MuJoCo): the robot enters along +x through a rigid guide that ends at the
origin (the cardia / the vessel entry); z is "up" in the pictures. Gravity is off (see README): at 15 kPa a
free 10 mm rod would sag metres under gravity, and the authors' SOFA scene runs without it too.

An anatomy is pure physics-side description: it adds its walls to an ``MjSpec`` and, given simulated time,
returns the prescribed wall rest displacement and any external force on the robot's links. This module
holds the base class; each concrete anatomy is one module of ``jedp.anatomies``. The task (targets,
reward) lives in ``jedp.envs``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import mujoco
import numpy as np

from jedp.sim.walls import PatchSet


@dataclass(frozen=True)
class GreenZone:
    """A spherical region (mm) where targets are drawn, optionally labelled with a branch."""

    center_mm: tuple[float, float, float]
    radius_mm: float
    branch: str | None = None

    def contains(self, p_mm: np.ndarray) -> bool:
        return float(np.linalg.norm(np.asarray(p_mm) - np.asarray(self.center_mm))) <= self.radius_mm


class Anatomy(ABC):
    """Base class: walls built into a spec, and their motion as a function of time."""

    name: str = "anatomy"
    #: Where the straight, un-inserted robot's tip sits on the entry axis (mm past the guide's end).
    initial_tip_x_mm: float = 30.0
    #: Period of the anatomy's motion (s); episodes start at a random phase within it.
    motion_period_s: float = 1.0
    #: Names of rigid geoms that are part of the anatomy's own wall (the vessels' flow divider), as opposed to the
    #: entry guide it is reached through; names the model lacks are skipped (``wall_geom_ids``).
    rigid_wall_geoms: tuple[str, ...] = ("carina",)

    def __init__(self) -> None:
        self.patches = PatchSet()
        self._arrays: dict[str, np.ndarray] | None = None

    @property
    def arrays(self) -> dict[str, np.ndarray]:
        if self._arrays is None:
            self._arrays = self.patches.arrays()
        return self._arrays

    def attach_robot(self, robot) -> None:
        """Called by the physics once the robot (a ``RobotConfig``) is known; anatomies whose loads depend on
        the robot's size (e.g. flow drag) read it here."""
        return None

    def robot_base_pos_m(self, robot_length_mm: float, tip_offset_mm: float) -> np.ndarray:
        """Carriage position putting the straight robot's tip at ``initial_tip_x_mm`` on the entry axis."""
        return np.array([(self.initial_tip_x_mm - robot_length_mm - tip_offset_mm) * 1e-3, 0.0, 0.0])

    @abstractmethod
    def build(self, spec: mujoco.MjSpec) -> None:
        """Add walls, guide tube and decoration to ``spec``; fill ``self.patches``."""

    @abstractmethod
    def wall_motion_basis_m(self) -> np.ndarray:
        """Per-patch weights ``B`` (``n_signals x n_patches``, m) of the wall motion ``d(t) = s(t) @ B``.

        Writing the motion as a few time signals times fixed per-patch shapes makes a whole control period
        of wall motion one small matrix product.
        """

    @abstractmethod
    def wall_motion_signals(self, t_s: float | np.ndarray) -> np.ndarray:
        """The time signals ``s(t)`` (``(n_signals,)``, or ``(n, n_signals)`` for ``n`` times)."""

    def wall_displacement_m(self, t_s: float | np.ndarray) -> np.ndarray:
        """Prescribed inward rest displacement of every wall patch at time ``t_s`` (m).

        A scalar time gives one value per patch; an array of ``n`` times gives ``(n, n_patches)``.
        """
        return self.wall_motion_signals(t_s) @ self.wall_motion_basis_m()

    def link_forces_n(self, t_s: float | np.ndarray, link_pos_m: np.ndarray) -> np.ndarray | None:
        """External force (N, world frame) on each robot link, or None when the anatomy exerts none.

        ``(n_links, 3)`` for a scalar time, ``(n, n_links, 3)`` for an array of ``n`` times.
        """
        return None

    @property
    def exerts_link_forces(self) -> bool:
        """Whether ``link_forces_n`` can return forces (lets the physics skip the call every substep)."""
        return type(self).link_forces_n is not Anatomy.link_forces_n

    @property
    @abstractmethod
    def green_zones(self) -> tuple[GreenZone, ...]:
        """Regions where targets are drawn."""

    def branch_of(self, p_mm: np.ndarray) -> str | None:
        """Branch label of a point (None for anatomies without branches)."""
        return None

    def route_mm(self, target_mm: np.ndarray, branch: str | None) -> np.ndarray | None:
        """The lumen's centreline from the entry to a target (world points, mm, ~2 mm apart), for a
        model-based controller that steers along the lumen (the preoperative map a real navigation has);
        None where a straight line to the target is the route (no branches to choose between)."""
        return None

    def backtrack_mm(self, tip_mm: np.ndarray, branch: str | None) -> np.ndarray | None:
        """Where a tip that has gone into a branch other than ``branch`` must first return to (world, mm): the
        point where the branches part. None while the tip is not past the parting in another branch."""
        return None

    def add_green_zone_sites(self, spec: mujoco.MjSpec, alpha: float) -> None:
        """Translucent spheres showing the green zones (site group 3: drawn by the env's renderer only)."""
        for i, zone in enumerate(self.green_zones):
            unnamed = "green_zone" if i == 0 else f"green_zone_{i}"
            spec.worldbody.add_site(
                name=unnamed if zone.branch is None else f"green_zone_{zone.branch}",
                pos=np.asarray(zone.center_mm) * 1e-3,
                size=[zone.radius_mm * 1e-3, 0, 0],
                rgba=[0.1, 0.8, 0.2, alpha],
                group=3,
            )


def wall_geom_ids(physics) -> set[int]:
    """Geom ids of the anatomy's own wall in a compiled ``EndoscopePhysics``: every geom of its compliant patches
    and its named rigid wall parts (``Anatomy.rigid_wall_geoms``), not the entry guide (oesophageal overtube,
    vascular sheath) or the plates around it that the robot slides through."""
    m = physics.model
    bodies = {int(m.jnt_bodyid[m.joint(n).id]) for n in physics.anatomy.patches.joint_names}
    named = set(physics.anatomy.rigid_wall_geoms)
    return {g for g in range(m.ngeom) if int(m.geom_bodyid[g]) in bodies or m.geom(g).name in named}
