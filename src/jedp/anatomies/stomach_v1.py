"""The stomach of ``JEDP/Stomach-v1``: an adult fasting stomach whose greater curvature the shaft leans on.

v0's stomach is a wide, short lumen that the robot never touches; v1 is built so that the physics the
paper's claims depend on happens: the robot enters through the cardia, its passive shaft leans on and
slides along the greater curvature as a gastroscope's does, and peristalsis, tissue stiffness and robot
stiffness act on it through that contact.

Geometry (world frame: the robot enters along +x through the cardia at the origin; z up), each number
with its source (``../shared/notes/anatomy-facts.md`` collects them):

- **cardia** (gastro-oesophageal junction): lumen radius 6 mm (12 mm diameter), so the 10 mm scope passes
  it touching its wall. Source: 7-17 mm diameter under 18-37 cmH2O (McMahon et al., AJP-GI 292:G377, 2007).
- **body**: lumen radius 20 mm, 70 mm straight. Source: a fasting volume of 182 +- 11 mL (Kuiken et al.,
  AJP 277:G1217, 1999) over a 184-226 mm long stomach (MRI) is a tube of ~17 mm radius.
- **J-bend** (incisura): 150 deg about a 42 mm radius; the greater curvature outside, the lesser inside
  (Gray's Anatomy, 20th ed.).
- **antrum**: lumen radius 20 -> 11 mm, 40 mm straight. Source: fasting antral circumference 64 mm, about
  20 mm in diameter (Ahluwalia et al., AJP 266, 1994).
- **centreline**, cardia to the antrum's end: 70 + 110 + 40 = 220 mm. Source: stomach length 184-226 mm
  (MRI).
- **wall**: 3 mm thick, E = 3000 Pa. Source: body 2.0 +- 0.4 mm, antrum 5.1 +- 1.6 mm (CT; Pickhardt &
  Asher, AJR 181:973, 2003); E as in the paper's SOFA scene.
- **entry**: the body axis is 45 deg off the insertion axis, turned towards the lesser curvature: the
  oesophagus meets the stomach at an angle (the angle of His), so the scope points at the greater
  curvature and its shaft leans on it on the way, as in Cotton & Williams, *Practical Gastrointestinal
  Endoscopy*, ch. 4. The angle itself is assumed (no stored source gives the oesophageal axis against the
  body's). It was chosen by measurement: at 25 deg the shaft met the greater curvature only past ~90 mm of
  insertion, and a passive link touched the stomach wall (not the oesophageal guide) in 23 % of the
  resolved-rate controller's steps; at 45 deg with the 6 mm cardia, 59 %.
- **oesophagus**: a rigid, lubricated overtube (6 rods, 6 mm inner radius, 300 mm), modelled frictionless.
  Most of the shaft lies in it, so most contacts are with it; with their friction rows they made up two
  thirds of the constraint rows in contact (``benchmarks/results/substep_profile.md``).

The greater : lesser curvature ratio here is 1.7, not Gray's 4-5: the fundus dome, which makes most of
that difference, is not modelled because the robot never reaches it ("model the wall only where the
robot can reach it").

Peristalsis is a **force**: a sinusoidal contraction travelling along both curvatures, a pressure
``p(s, angle, t) = scale * p0 * |cos angle| * sin(2 pi t / T - 2 pi s / lambda)`` pushing each patch
inward. A free patch then moves by ``p h / E_t`` (3 mm at the defaults), so a softer wall moves more
under the same muscle force; a patch held by the robot pushes on it instead. ``p0`` = 3 kPa (22 mmHg):
below the 73 mmHg antral peak of high-resolution manometry, since it acts along the whole curvature.
The period is 4 s, not the physiological ~20 s (3 contractions/min, MRI), and the wave travels at
11 mm/s instead of 1.6-2.7 mm/s (Kwiatek et al., JMRI 24:1101, 2006): time-compressed 5x so that an
episode of 9 s sees two cycles of disturbance rather than a slow drift.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import mujoco
import numpy as np

from jedp.anatomies.registry import AnatomyEntry, knob_factory, random_bend_pulls, register_anatomy
from jedp.sim.anatomy import Anatomy, GreenZone
from jedp.sim.physics import SimConfig
from jedp.sim.robot import RobotConfig
from jedp.sim.walls import TissueConfig, add_guide_tube, add_ring_patches


@dataclass(frozen=True)
class StomachV1Config:
    """Adult fasting stomach geometry, wall mechanics and peristaltic force."""

    tissue: TissueConfig = field(
        default_factory=lambda: TissueConfig(
            patch_radius_mm=6.0, travel_mm=12.0, outward_travel_mm=4.0, thickness_mm=3.0
        )
    )
    """Wall tissue mechanics: patches of 6 mm radius (12 around leave gaps of ~2 mm in the body) that a
    pushing robot moves out by at most 4 mm, so that the robot's 5 mm tip cannot poke between them."""
    entry_angle_deg: float = 45.0
    """Angle between the insertion axis (+x) and the body axis, the body turning towards +z (lesser side)."""
    body_length_mm: float = 70.0
    """Straight body from the cardia to the start of the J-bend."""
    bend_radius_mm: float = 42.0
    """Radius of the J-bend's centreline."""
    bend_angle_deg: float = 150.0
    """How far the J-bend turns the centreline."""
    antrum_length_mm: float = 40.0
    """Straight antrum after the bend."""
    cardia_radius_mm: float = 6.0
    """Lumen radius at the cardia."""
    body_radius_mm: float = 20.0
    """Lumen radius of the body and the bend."""
    antrum_radius_mm: float = 11.0
    """Lumen radius at the antrum's end."""
    flare_length_mm: float = 30.0
    """Arc length over which the lumen widens from the cardia to the body."""
    ring_spacing_mm: float = 14.0
    """Distance between wall rings along the centreline."""
    n_around: int = 12
    """Patches per ring."""
    peristalsis_pressure_pa: float = 3000.0
    """Pressure amplitude of the peristaltic contraction (before ``peristalsis_scale``)."""
    peristalsis_period_s: float = 4.0
    """Period of the wave."""
    peristalsis_wavelength_mm: float = 45.0
    """Wavelength of the wave travelling along the curvatures."""
    peristalsis_scale: float = 1.0
    """Multiplies the force; 2.0 is the paper's doubled-peristalsis condition."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.peristalsis_scale) and self.peristalsis_scale >= 0):
            raise ValueError(
                f"StomachV1Config.peristalsis_scale must be finite and >= 0, got {self.peristalsis_scale!r}"
            )
        if self.peristalsis_period_s <= 0:
            raise ValueError(f"StomachV1Config.peristalsis_period_s must be > 0, got {self.peristalsis_period_s!r}")
        if not 0 < self.body_radius_mm < self.bend_radius_mm:
            raise ValueError(
                f"StomachV1Config.body_radius_mm must lie in (0, bend_radius_mm={self.bend_radius_mm}), "
                f"got {self.body_radius_mm!r}"
            )

    @property
    def bend_length_mm(self) -> float:
        return self.bend_radius_mm * math.radians(self.bend_angle_deg)

    @property
    def length_mm(self) -> float:
        """Centreline length from the cardia to the antrum's end."""
        return self.body_length_mm + self.bend_length_mm + self.antrum_length_mm


class StomachV1(Anatomy):
    """A J-shaped adult stomach: cardia at the origin, body, J-bend (greater curvature outside), antrum.

    Angle 0 around the centreline is the greater curvature (the outside of the bend, the -z side of the
    body), angle pi the lesser curvature.
    """

    name = "stomach_v1"
    initial_tip_x_mm = 4.0

    def __init__(self, cfg: StomachV1Config | None = None) -> None:
        super().__init__()
        self.cfg = cfg or StomachV1Config()
        self.motion_period_s = self.cfg.peristalsis_period_s

    # ------------------------------------------------------------------ geometry
    def centerline(self, s_mm: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Point (m), unit tangent and unit normal towards the greater curvature at arc length ``s``."""
        c = self.cfg
        a0 = math.radians(c.entry_angle_deg)

        def direction(phi: float) -> tuple[np.ndarray, np.ndarray]:
            # The centreline turns towards +z (counter-clockwise seen from -y); its outside is the greater side.
            t = np.array([math.cos(phi), 0.0, math.sin(phi)])
            return t, np.array([math.sin(phi), 0.0, -math.cos(phi)])

        if s_mm <= c.body_length_mm:
            t, n = direction(a0)
            return t * s_mm * 1e-3, t, n
        t0, n0 = direction(a0)
        start = t0 * c.body_length_mm
        center = start - n0 * c.bend_radius_mm
        u = min(s_mm - c.body_length_mm, c.bend_length_mm)
        phi = a0 + u / c.bend_radius_mm
        t, n = direction(phi)
        p = center + n * c.bend_radius_mm
        if s_mm > c.body_length_mm + c.bend_length_mm:
            p = p + t * (s_mm - c.body_length_mm - c.bend_length_mm)
        return p * 1e-3, t, n

    def radius_mm(self, s_mm: float) -> float:
        c = self.cfg
        u = min(max(s_mm / c.flare_length_mm, 0.0), 1.0)
        r = c.cardia_radius_mm + (c.body_radius_mm - c.cardia_radius_mm) * u * u * (3.0 - 2.0 * u)
        taper_start = c.body_length_mm + 0.5 * c.bend_length_mm
        v = min(max((s_mm - taper_start) / (c.length_mm - taper_start), 0.0), 1.0)
        return r + (c.antrum_radius_mm - c.body_radius_mm) * v * v * (3.0 - 2.0 * v)

    def build(self, spec: mujoco.MjSpec) -> None:
        c = self.cfg
        add_guide_tube(
            spec,
            name="esophagus",
            start_m=np.array([-0.30, 0.0, 0.0]),
            end_m=np.array([-0.002, 0.0, 0.0]),
            inner_radius_mm=6.0,
            # A lubricated overtube: frictionless, so that its many contacts with the shaft stay cheap.
            frictionless=True,
        )
        n_rings = int(round(c.length_mm / c.ring_spacing_mm))
        spacing = c.length_mm / n_rings
        for i in range(n_rings):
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
                radius_fn=lambda ang, s=s: self.radius_mm(s),
                n_around=c.n_around,
                arc_mm=s,
                spacing_mm=spacing,
            )
        self.add_green_zone_sites(spec, alpha=0.10)

    # ------------------------------------------------------------------ motion
    def wall_motion_basis_m(self) -> np.ndarray:
        # Force-defined: a free patch moves by p h / E_t. A sin(w t - lag) = A cos(lag) sin(w t) - A sin(lag) cos(w t).
        c = self.cfg
        a = self.arrays
        free_mm = c.peristalsis_scale * c.peristalsis_pressure_pa * c.tissue.thickness_mm / c.tissue.young_modulus
        amp = free_mm * 1e-3 * np.abs(np.cos(a["angle"]))
        lag = 2.0 * math.pi * a["arc_mm"] / c.peristalsis_wavelength_mm
        return np.stack([amp * np.cos(lag), -amp * np.sin(lag)])

    def wall_motion_signals(self, t_s: float | np.ndarray) -> np.ndarray:
        phase = 2.0 * math.pi * np.asarray(t_s, dtype=float)[..., None] / self.cfg.peristalsis_period_s
        return np.concatenate([np.sin(phase), np.cos(phase)], axis=-1)

    @property
    def green_zones(self) -> tuple[GreenZone, ...]:
        # The wall of the J-bend and the antrum, where a gastroscope inspects after following the curvature.
        c = self.cfg
        zones = []
        for s in (c.body_length_mm + 0.35 * c.bend_length_mm, c.body_length_mm + 0.8 * c.bend_length_mm):
            p, _, _ = self.centerline(s)
            zones.append(GreenZone(center_mm=tuple(float(x) for x in p * 1e3), radius_mm=32.0))
        return tuple(zones)


make_stomach_v1 = knob_factory(StomachV1, StomachV1Config)


#: The robot of v1: longer, so that it reaches the antrum along the greater curvature. The bending section
#: is 3 of 24 links (12.5 %), so the passive shaft is 87.5 % (the paper: over 85 %). Its bending modes are
#: damped at least 5 % (loss factor 0.1, assumed for soft silicone; ``RobotConfig.damping_model``): v0's
#: stiffness-proportional damping alone leaves the first mode at about 2 %.
ROBOT_V1 = RobotConfig(n_links=24, length_mm=264.0, insertion_max_mm=230.0).with_target_damping(0.05)
#: Time stepping of Stomach-v1: in contact most of the time, where Newton's constraint solve is most of a
#: step, PGS with an elliptic friction cone is ~1.7x faster and as close to a 1 ms converged reference as
#: Newton at 5 ms (``benchmarks/results/solver_accuracy.md``). Vessel-v1 keeps Newton: with its stiffer
#: contacts, PGS cut the resolved-rate controller's hits from 7 to 5 of 10. Both v1 anatomies detect
#: robot-patch contacts through explicit pairs (``SimConfig.wall_pairs``: bit for bit the same, cheaper).
SIM_V1 = SimConfig(solver="pgs", cone="elliptic", wall_pairs=True)
#: Env defaults of the v1 anatomies: 5 mm per unit, so at the action limit 0.4 the drive advances 2 mm per
#: decision (33 mm/s, under its 40).
ENV_KWARGS_V1 = {"insertion_gain_mm": 5.0}


def scripted_actuation(rng: np.random.Generator) -> list[np.ndarray]:
    """Insert straight along the greater curvature, then bend in a random direction while inserting on."""
    depth = rng.uniform(100.0, 200.0)
    pulls = random_bend_pulls(rng, 1.0, 5.5)
    return [np.array([0.0, 0.0, 0.0, 0.0, depth - 25.0]), np.concatenate([pulls, [depth]])]


ENTRY = register_anatomy(
    AnatomyEntry(
        name="stomach_v1",
        env_id="JEDP/Stomach-v1",
        make=make_stomach_v1,
        # 150 decisions of 60 ms (9 s): at 2 mm of insertion per decision the deepest target (~200 mm of
        # insertion) takes ~100 decisions, leaving room to steer.
        max_episode_steps=150,
        insertion_max_mm=ROBOT_V1.insertion_max_mm,
        robot=ROBOT_V1,
        env_kwargs={**ENV_KWARGS_V1, "sim": SIM_V1},
        scripted_actuation=scripted_actuation,
        min_target_separation_mm=7.0,
        targets_on_wall_mm=2.0,
        # Peristalsis moves a free patch by 6 |cos angle| mm peak to peak: keep targets where it moves >= 4 mm.
        min_target_motion_mm=4.0,
        targets_file="stomach_v1.json",
        hyperparams="JEDP/Stomach-v0",
        tissue_young_modulus=StomachV1Config().tissue.young_modulus,
    )
)
