"""The stomach of ``JEDP/Stomach-v0``: a J-shaped lumen of spring-mounted wall patches with a peristaltic wave."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import mujoco
import numpy as np

from jedp.anatomies.registry import AnatomyEntry, knob_factory, random_bend_pulls, register_anatomy
from jedp.sim.anatomy import Anatomy, GreenZone
from jedp.sim.walls import TissueConfig, add_guide_tube, add_ring_patches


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


make_stomach = knob_factory(Stomach, StomachConfig)


def scripted_actuation(rng: np.random.Generator) -> list[np.ndarray]:
    """One waypoint: bend in a random direction, insert."""
    pulls = random_bend_pulls(rng, 0.5, 5.5)
    depth = rng.uniform(0.0, 40.0)
    return [np.concatenate([pulls, [depth]])]


ENTRY = register_anatomy(
    AnatomyEntry(
        name="stomach",
        env_id="JEDP/Stomach-v0",
        make=make_stomach,
        max_episode_steps=100,
        insertion_max_mm=50.0,
        scripted_actuation=scripted_actuation,
        # The 3 mm success spheres of two targets never overlap.
        min_target_separation_mm=7.0,
        targets_file="stomach.json",
        tissue_young_modulus=StomachConfig().tissue.young_modulus,
    )
)
