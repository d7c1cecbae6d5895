"""The vessel of ``JEDP/Vessel-v0``: a trunk that bifurcates into an upper and a lower branch, with pulsatile flow."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import mujoco
import numpy as np

from jedp.anatomies.registry import AnatomyEntry, knob_factory, register_anatomy
from jedp.sim.anatomy import Anatomy, GreenZone
from jedp.sim.walls import TissueConfig, add_guide_tube, add_ring_patches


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
        self.link_area_m2 = 0.0  # frontal area of one robot link, known once the robot is attached

    def attach_robot(self, robot) -> None:
        self.link_area_m2 = 2.0 * robot.radius_m * robot.link_length_m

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


make_vessel = knob_factory(Vessel, VesselConfig)


def scripted_actuation(rng: np.random.Generator) -> list[np.ndarray]:
    """Insert to the bifurcation, steer into a branch, then advance along it."""
    up = rng.random() < 0.5
    cable = 1 if up else 3
    pull = rng.uniform(2.5, 5.0)
    first = rng.uniform(28.0, 34.0)
    second = first + rng.uniform(15.0, 45.0)
    steer = np.zeros(5)
    steer[cable] = pull
    # A small lateral pull spreads targets across the branch lumen.
    steer[rng.choice([0, 2])] = rng.uniform(0.0, 3.0)
    steer[4] = first
    final = steer.copy()
    final[cable] = pull * rng.uniform(0.3, 0.8)
    final[4] = second
    return [np.array([0, 0, 0, 0, first]), steer, final]


ENTRY = register_anatomy(
    AnatomyEntry(
        name="vessel",
        env_id="JEDP/Vessel-v0",
        make=make_vessel,
        max_episode_steps=150,
        insertion_max_mm=90.0,  # the targets lie deep in the branches
        scripted_actuation=scripted_actuation,
        # A branch is only ~6 mm wide, so targets may share part of a success sphere.
        min_target_separation_mm=3.0,
        targets_file="vessel.json",
        branches=("upper", "lower"),
        tissue_young_modulus=VesselConfig().tissue.young_modulus,
    )
)
