"""Anatomies the endoscope navigates: geometry, wall mechanics and their time-varying motion.

World frame (mm in docs, m in MuJoCo): the robot enters along +x through a rigid guide that ends at the
origin (the cardia / the vessel entry); z is "up" in the pictures. Gravity is off (see README): at 15 kPa a
free 10 mm rod would sag metres under gravity, and the authors' SOFA scene runs without it too.

An anatomy is pure physics-side description: it adds its walls to an ``MjSpec`` and, given simulated time,
returns the prescribed wall rest displacement and any external force on the robot's links. The task
(targets, reward) lives in ``jedp.envs``.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import mujoco
import numpy as np

from jedp.sim.walls import PatchSet, TissueConfig, add_guide_tube, add_ring_patches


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

    def __init__(self) -> None:
        self.patches = PatchSet()
        self._arrays: dict[str, np.ndarray] | None = None

    @property
    def arrays(self) -> dict[str, np.ndarray]:
        if self._arrays is None:
            self._arrays = self.patches.arrays()
        return self._arrays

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

    def add_green_zone_sites(self, spec: mujoco.MjSpec, alpha: float) -> None:
        """Translucent spheres showing the green zones (site group 3: drawn by the env's renderer only)."""
        for zone in self.green_zones:
            spec.worldbody.add_site(
                name="green_zone" if zone.branch is None else f"green_zone_{zone.branch}",
                pos=np.asarray(zone.center_mm) * 1e-3,
                size=[zone.radius_mm * 1e-3, 0, 0],
                rgba=[0.1, 0.8, 0.2, alpha],
                group=3,
            )


@dataclass(frozen=True)
class StomachConfig:
    """Stomach geometry and peristalsis."""

    tissue: TissueConfig = field(default_factory=TissueConfig)
    """Wall tissue mechanics."""
    curvature_radius_mm: float = 90.0
    """Radius of the centreline arc (the stomach bends from the cardia towards the antrum)."""
    arc_length_mm: float = 110.0
    """Length of the modelled lumen along its centreline."""
    n_rings: int = 10
    """Wall rings along the centreline."""
    n_around: int = 12
    """Patches per ring."""
    cardia_radius_mm: float = 12.0
    """Lumen radius at the cardia (entry)."""
    body_radius_mm: float = 30.0
    """Lumen radius of the stomach body."""
    flare_length_mm: float = 35.0
    """Arc length over which the lumen widens from the cardia to the body."""
    greater_curvature_bulge: float = 0.3
    """Extra relative radius on the greater-curvature side (outer wall)."""
    peristalsis_amplitude_mm: float = 3.0
    """Wall displacement amplitude of the peristaltic wave (before ``peristalsis_scale``)."""
    peristalsis_period_s: float = 2.0
    """Period of the wave."""
    peristalsis_wavelength_mm: float = 60.0
    """Wavelength of the wave travelling along the lesser and greater curvature."""
    peristalsis_scale: float = 1.0
    """Multiplies the amplitude; 2.0 is the paper's doubled-peristalsis condition."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.peristalsis_scale) and self.peristalsis_scale >= 0):
            raise ValueError(f"StomachConfig.peristalsis_scale must be finite and >= 0, got {self.peristalsis_scale!r}")
        if self.peristalsis_period_s <= 0:
            raise ValueError(f"StomachConfig.peristalsis_period_s must be > 0, got {self.peristalsis_period_s!r}")
        if self.n_rings < 2:
            raise ValueError(f"StomachConfig.n_rings must be >= 2, got {self.n_rings!r}")
        if self.n_around < 6:
            raise ValueError(f"StomachConfig.n_around must be >= 6, got {self.n_around!r}")


class Stomach(Anatomy):
    """A J-shaped lumen: cardia at the origin, the centreline curving from +x down towards -z.

    Angle 0 around the centreline is the outer wall (greater curvature, +z side), angle pi the inner wall
    (lesser curvature). Peristalsis: a sinusoidal wave ``d = A w sin(2 pi t / T - 2 pi s / lambda)`` on
    the patches, with weight ``w = |cos(angle)|`` so the wave runs along the lesser and the greater
    curvature and fades on the lateral walls.
    """

    name = "stomach"
    initial_tip_x_mm = 30.0

    def __init__(self, cfg: StomachConfig | None = None) -> None:
        super().__init__()
        self.cfg = cfg or StomachConfig()
        self.motion_period_s = self.cfg.peristalsis_period_s

    def centerline(self, s_mm: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Point (m), unit tangent and unit outward normal (towards the greater curvature) at arc ``s``."""
        rc = self.cfg.curvature_radius_mm
        phi = s_mm / rc
        p = np.array([rc * math.sin(phi), 0.0, -rc * (1.0 - math.cos(phi))]) * 1e-3
        tangent = np.array([math.cos(phi), 0.0, -math.sin(phi)])
        outward = np.array([math.sin(phi), 0.0, math.cos(phi)])
        return p, tangent, outward

    def radius_mm(self, s_mm: float, angle: float) -> float:
        c = self.cfg
        u = min(max(s_mm / c.flare_length_mm, 0.0), 1.0)
        smooth = u * u * (3.0 - 2.0 * u)
        base = c.cardia_radius_mm + (c.body_radius_mm - c.cardia_radius_mm) * smooth
        return base * (1.0 + c.greater_curvature_bulge * smooth * max(0.0, math.cos(angle)))

    def build(self, spec: mujoco.MjSpec) -> None:
        c = self.cfg
        add_guide_tube(
            spec,
            name="esophagus",
            start_m=np.array([-0.12, 0.0, 0.0]),
            end_m=np.array([-0.002, 0.0, 0.0]),
            inner_radius_mm=7.0,
        )
        spacing = c.arc_length_mm / c.n_rings
        for i in range(c.n_rings):
            s = (i + 0.5) * spacing
            p, t, n = self.centerline(s)
            add_ring_patches(
                spec,
                self.patches,
                c.tissue,
                prefix=f"wall_r{i}",
                center_m=p,
                tangent=t,
                outward=n,
                radius_fn=lambda ang, s=s: self.radius_mm(s, ang),
                n_around=c.n_around,
                arc_mm=s,
                spacing_mm=spacing,
            )
        self.add_green_zone_sites(spec, alpha=0.12)

    def wall_motion_basis_m(self) -> np.ndarray:
        # A sin(w t - lag) = A cos(lag) sin(w t) - A sin(lag) cos(w t): two signals for the travelling wave.
        c = self.cfg
        a = self.arrays
        amp = c.peristalsis_scale * c.peristalsis_amplitude_mm * 1e-3 * np.abs(np.cos(a["angle"]))
        lag = 2.0 * math.pi * a["arc_mm"] / c.peristalsis_wavelength_mm
        return np.stack([amp * np.cos(lag), -amp * np.sin(lag)])

    def wall_motion_signals(self, t_s: float | np.ndarray) -> np.ndarray:
        phase = 2.0 * math.pi * np.asarray(t_s, dtype=float)[..., None] / self.cfg.peristalsis_period_s
        return np.concatenate([np.sin(phase), np.cos(phase)], axis=-1)

    @property
    def green_zones(self) -> tuple[GreenZone, ...]:
        return (GreenZone(center_mm=(55.0, 0.0, -6.0), radius_mm=18.0),)


@dataclass(frozen=True)
class VesselConfig:
    """Bifurcated vessel geometry, wall pulsation and pulsatile flow."""

    tissue: TissueConfig = field(default_factory=lambda: TissueConfig(young_modulus=6000.0, thickness_mm=2.0))
    """Vessel wall mechanics (stiffer and thinner than the stomach)."""
    trunk_length_mm: float = 60.0
    """Length of the parent vessel from the sheath to the bifurcation."""
    trunk_radius_mm: float = 9.0
    """Lumen radius of the parent vessel."""
    branch_length_mm: float = 50.0
    """Length of each daughter branch."""
    branch_radius_mm: float = 8.0
    """Lumen radius of each daughter branch."""
    branch_angle_deg: float = 30.0
    """Angle of each branch from the trunk axis (upper +z, lower -z)."""
    ring_spacing_mm: float = 7.5
    """Distance between wall rings."""
    n_around: int = 10
    """Patches per ring."""
    heart_rate_hz: float = 1.2
    """Cardiac frequency of flow and wall pulsation (72 bpm)."""
    pulsation_amplitude_mm: float = 1.0
    """Radial wall pulsation amplitude (outward in systole)."""
    flow_speed_m_s: float = 0.25
    """Mean blood speed; the drag follows 0.5 rho Cd A v|v| with v = mean (1 + 0.6 sin(2 pi f t))."""
    blood_density: float = 1060.0
    """kg/m^3."""
    drag_coefficient: float = 1.2
    """Cross-flow drag coefficient of a cylinder segment."""
    peristalsis_scale: float = 1.0
    """Multiplies pulsation and flow drag (the env kwarg name is shared with the stomach)."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.peristalsis_scale) and self.peristalsis_scale >= 0):
            raise ValueError(f"VesselConfig.peristalsis_scale must be finite and >= 0, got {self.peristalsis_scale!r}")
        if not 5.0 <= self.branch_angle_deg <= 80.0:
            raise ValueError(f"VesselConfig.branch_angle_deg must lie in [5, 80], got {self.branch_angle_deg!r}")


class Vessel(Anatomy):
    """A straight parent vessel along +x that splits into an upper (+z) and a lower (-z) branch.

    Pulsatile flow: a drag force on every robot link along the local flow direction (the trunk axis
    before the bifurcation, the axis of the nearer branch after it), varying at the cardiac frequency.
    Wall pulsation: all patches move outward together, ``d = -A (1 + sin(2 pi f t)) / 2``.
    """

    name = "vessel"
    initial_tip_x_mm = 30.0

    def __init__(self, cfg: VesselConfig | None = None) -> None:
        super().__init__()
        self.cfg = cfg or VesselConfig()
        c = self.cfg
        self.motion_period_s = 1.0 / c.heart_rate_hz
        self.bifurcation_m = np.array([c.trunk_length_mm * 1e-3, 0.0, 0.0])
        a = math.radians(c.branch_angle_deg)
        self.branch_dirs = {
            "upper": np.array([math.cos(a), 0.0, math.sin(a)]),
            "lower": np.array([math.cos(a), 0.0, -math.sin(a)]),
        }
        self.link_area_m2 = 0.0  # set by the physics once the robot is known

    def build(self, spec: mujoco.MjSpec) -> None:
        c = self.cfg
        add_guide_tube(
            spec,
            name="sheath",
            start_m=np.array([-0.12, 0.0, 0.0]),
            end_m=np.array([-0.002, 0.0, 0.0]),
            inner_radius_mm=7.0,
        )
        up = np.array([0.0, 0.0, 1.0])
        n_trunk = max(2, int(round(c.trunk_length_mm / c.ring_spacing_mm)))
        sp = c.trunk_length_mm / n_trunk
        for i in range(n_trunk):
            s = (i + 0.5) * sp
            add_ring_patches(
                spec,
                self.patches,
                c.tissue,
                prefix=f"trunk_r{i}",
                center_m=np.array([s * 1e-3, 0.0, 0.0]),
                tangent=np.array([1.0, 0.0, 0.0]),
                outward=up,
                radius_fn=lambda ang: c.trunk_radius_mm,
                n_around=c.n_around,
                arc_mm=s,
                spacing_mm=sp,
                group=0,
                rgba=(0.8, 0.25, 0.25, 0.3),
            )
        n_branch = max(2, int(round(c.branch_length_mm / c.ring_spacing_mm)))
        spb = c.branch_length_mm / n_branch
        # Branch rings start where they clear each other (near the carina the two lumens overlap).
        start = c.branch_radius_mm / math.tan(math.radians(c.branch_angle_deg)) * 0.9
        for g, (label, d) in enumerate(self.branch_dirs.items(), start=1):
            normal = np.cross(np.cross(d, up), d)
            for i in range(n_branch):
                s = start + (i + 0.5) * (c.branch_length_mm - start) / n_branch
                add_ring_patches(
                    spec,
                    self.patches,
                    c.tissue,
                    prefix=f"{label}_r{i}",
                    center_m=self.bifurcation_m + d * s * 1e-3,
                    tangent=d,
                    outward=normal,
                    radius_fn=lambda ang: c.branch_radius_mm,
                    n_around=c.n_around,
                    arc_mm=c.trunk_length_mm + s,
                    spacing_mm=spb,
                    group=g,
                    rgba=(0.8, 0.25, 0.25, 0.3),
                )
        # Carina: the rigid apex between the branches.
        spec.worldbody.add_geom(
            name="carina",
            type=mujoco.mjtGeom.mjGEOM_CAPSULE,
            fromto=np.concatenate([self.bifurcation_m + [0.008, 0.0, 0.0], self.bifurcation_m + [0.03, 0.0, 0.0]]),
            size=[0.003, 0, 0],
            contype=2,
            conaffinity=1,
            friction=[0.1, 0.005, 0.0001],
            rgba=[0.7, 0.2, 0.2, 0.6],
        )
        self.add_green_zone_sites(spec, alpha=0.15)

    def pulse(self, t_s: float | np.ndarray) -> float | np.ndarray:
        """Cardiac waveform in [0, 1]."""
        return 0.5 * (1.0 + np.sin(2.0 * math.pi * self.cfg.heart_rate_hz * np.asarray(t_s, dtype=float)))

    def wall_motion_basis_m(self) -> np.ndarray:
        # Every patch moves outward together with the cardiac waveform.
        c = self.cfg
        return np.full((1, len(self.patches.joint_names)), -c.peristalsis_scale * c.pulsation_amplitude_mm * 1e-3)

    def wall_motion_signals(self, t_s: float | np.ndarray) -> np.ndarray:
        return np.asarray(self.pulse(t_s))[..., None]

    def link_forces_n(self, t_s: float | np.ndarray, link_pos_m: np.ndarray) -> np.ndarray | None:
        c = self.cfg
        if c.peristalsis_scale == 0 or c.flow_speed_m_s == 0:
            return None
        t = np.asarray(t_s, dtype=float)[..., None, None]
        v = c.flow_speed_m_s * (1.0 + 0.6 * np.sin(2.0 * math.pi * c.heart_rate_hz * t))
        magnitude = c.peristalsis_scale * 0.5 * c.blood_density * c.drag_coefficient * self.link_area_m2 * v * np.abs(v)
        dirs = np.tile(np.array([1.0, 0.0, 0.0]), (len(link_pos_m), 1))
        past = link_pos_m[:, 0] > self.bifurcation_m[0]
        dirs[past & (link_pos_m[:, 2] >= 0)] = self.branch_dirs["upper"]
        dirs[past & (link_pos_m[:, 2] < 0)] = self.branch_dirs["lower"]
        # Only links inside the vessel (past the sheath) feel the blood flow.
        inside = (link_pos_m[:, 0] > 0)[:, None]
        return magnitude * dirs * inside

    @property
    def green_zones(self) -> tuple[GreenZone, ...]:
        c = self.cfg
        s = c.trunk_length_mm + 0.0
        zones = []
        for label, d in self.branch_dirs.items():
            center = np.array([s, 0.0, 0.0]) + d * (c.branch_length_mm * 0.6)
            zones.append(GreenZone(center_mm=tuple(float(x) for x in center), radius_mm=12.0, branch=label))
        return tuple(zones)

    def branch_of(self, p_mm: np.ndarray) -> str | None:
        if p_mm[0] <= self.cfg.trunk_length_mm:
            return None
        return "upper" if p_mm[2] >= 0 else "lower"
