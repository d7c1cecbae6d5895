"""The vessel of ``JEDP/Vessel-v1``: an aortic bifurcation scaled to Stomach-v1's robot, with pulsatile flow.

v0's vessel is a trunk and two branches sized for v0's 150 mm robot. v1 is built on Stomach-v1's principles,
for Stomach-v1's robot (``ROBOT_V1``, so that a stomach policy can be fine-tuned here): sourced dimensions
scaled by one stated factor, a compliant wall that pulsates under a pressure, blood flow that drags on
every link, and targets on the wall near the ends of both iliacs.

Geometry (world frame: the robot enters along +x from a sheath ending at the origin; the bifurcation plane
is parallel to x-z, "upper" iliac +z, "lower" -z, as in v0; the vessel then bends out of that plane towards
+y), each number with its source (``../shared/notes/anatomy-facts.md``, "Aortic bifurcation"). **Every human
length is scaled x 2.0** (``SCALE``): the robot is 10 mm thick and a 9.7 mm iliac cannot take it. At x 1.6
(a 15.5 mm iliac) the tip's front came within 2 mm of the iliac's wall in only one of five full-pull poses
tried, too few for targets on the wall; at x 2.0 it does so at 3.5-6 mm of pull. Angles and the iliac :
aortic diameter ratio (0.59) are kept: against the human bifurcation the model is the same shape, twice
the size.

- **infrarenal aorta**: lumen diameter 16.5 mm (men; women 14.5) -> 33 mm. Source: CT (Ann Vasc Surg,
  2019). Modelled over its last 60 mm (30 mm human), as the robot needs (the renal arteries are not
  modelled).
- **funnel**: over the aorta's last 30 mm its depth out of the bifurcation plane narrows to an iliac's
  from the +y side only, so that its -y wall runs straight on into both iliacs and its in-plane walls
  meet theirs without a step (assumed shape; the note gives none).
- **common iliacs**: lumen diameter 9.7 mm (men; women 8.5) -> 19.4 mm. Source: as the aorta. 140 mm
  long (70 mm human: the common iliac and the start of the external iliac) from where their centrelines
  meet (~70 mm before the carina's end), as the robot needs: the targets lie in their last 41 %, at
  115-165 mm of insertion.
- **bifurcation angle**: 35 deg between the iliacs, 17.5 deg each off the aortic axis. Source: 35 +- 11
  deg (range 10-61) in the note; its left/right asymmetry of ~15 deg is not modelled.
- **bend (tortuosity)**: 20 mm past the sheath the whole vessel bends out of the bifurcation plane, towards
  +y, by 60 deg, and runs straight on from there; the bend's radius is 60 mm on the sheath's axis line
  (30 mm human), so ~49 mm on the aorta's axis, 65 mm on its -y wall and 56 mm on the iliacs' axes. The
  aorta follows the lumbar lordosis and the iliacs dive into the pelvis, as in a tortuous aortoiliac
  segment. Assumed: no stored source gives the sagittal angle. For scale, the modelled path (the aorta's
  inlet to an iliac's end) has a tortuosity index (centreline length over end-to-end distance) of 1.15,
  about the 1.16 +- 0.14 measured on CT for the common + external iliacs of adults without aneurysm,
  which rises with age ("Iliac artery tortuosity index in Chinese patients with or without aortic artery
  aneurysms", Ann Vasc Surg 2023, article S0890-5096(23)00149-8; Szonyi et al., J Clin Med 13:1705, 2024:
  tortuosity of every aortoiliac segment rises with age). These sources are not in the facts note. A
  cross-section is carried rigidly by the bend (``to_world_mm``), so the radii, the angle and the carina
  are unchanged.
- **carina** (flow divider): a rigid wedge whose faces are the iliacs' medial walls, where the divider is
  thinner than a 12 mm patch (the first 20-30 mm past the apex); wall patches elsewhere.
- **entry**: the sheath's axis runs 11 mm off the aorta's (towards -y, the outside of the bend) and 3 deg
  off its direction, so that the shaft leaves the sheath touching the -y wall, as a catheter lies on a
  vessel wall rather than down its centreline (assumed placement). A rigid plate around the sheath closes
  the model's upstream end.
- **wall**: patch springs ``k = E_t A / h`` with E_t = 3000 Pa (the paper's SOFA tissue, as Stomach-v1, so
  that Table II's 1500 Pa halves it) and h = 1.5 mm, chosen so that a free wall's radial compliance
  equals a thin-walled tube's of pressure-strain modulus ``Ep = E_t r / h``: 33 kPa in the aorta, 19 kPa
  in the iliacs, inside the note's 18-117 kPa.

**Why the bend** (Stomach-v1's principle: the shaft reaches its targets only by following a curved lumen,
leaning on its wall). This 15 kPa shaft is far softer than the flow's drag (a link 30 deg across the aortic
jet feels ~25 mN at peak; the shaft buckles at ~2 mN): in a straight vessel it lines up with the
streamlines and runs down the aorta's middle, and a passive link touched the vessel's wall (not the sheath)
in 17 % of the controllers' steps. A steeper entry (10-22 deg), an aorta bent 20-45 deg out of the plane
from the sheath's end, or an entry pressed into the wall gave contact at the inlet only; a bend of 30-50 deg
about 120-200 mm from the sheath's end gave 17-35 % of straight or steered insertion steps; 60 deg about
60 mm starting 20 mm in, 45-53 %, and with the aorta shortened to 60 mm and the iliacs lengthened to 140 mm
(so that the shaft spends more of an episode in the 19.4 mm iliac, where its 10 mm leaves 4.7 mm a side)
50-58 %. The shaft then rests on the carina and the medial and lateral iliac walls as it goes into either
branch, with the tip riding the outer (-y) wall of the bend. Measured on this geometry
(``benchmarks/results/condition_sensitivity_vessel_v1.md``, 10 episodes per condition): a passive link
touches the vessel's wall at the end of 39 % of the steps of successful nominal episodes (17 % before the
bend; Stomach-v1's target is 50 %), 64 % in the fixed-Jacobian controller's successes. Also tried: a lumen
modelled as systolic with the wall recoiling inward onto the shaft in diastole (same free motion, opposite
reference): one seed gave no larger pulsation effect and no larger tissue effect, so the wall moves outward
in systole as before.

**Pulsation is a pressure**, as Stomach-v1's peristalsis: ``p(t) = scale * p0 * w(t)`` pushes every patch
outward, so a free patch moves by ``p h / E_t`` = 0.4 mm at p0 = 800 Pa: 2.4 % of the aorta's and 4.1 % of
an iliac's diameter per beat, in the note's 2-5 % (a typical pulse pressure of ~40 mmHg, not in the note,
would strain a wall of this Ep 16-27 %: we match the strain, which is what the robot feels). A softer wall moves more;
a patch held by the robot pushes on it instead. ``w(t)``: a sin^2 systolic pulse over 35 % of the 1.2 Hz
(72 bpm, note) cycle, zero in diastole (assumed waveform: flow and pressure in phase, no backflow).

**Flow drag** acts on every link inside the vessel, with the local flow along the aorta's axis and, past
the aorta's end, along the axis of the iliac on the link's side (as v0). Peak systolic speed 1.2 m/s in
the aorta (note: 1-1.5 m/s) and 0.8 m/s in the iliacs (between the note's aortic value and its 0.4 m/s in
the femoral artery; the note has none for the iliacs), times ``w(t)``; blood density 1064 kg/m^3 (note).
v0 pushes each link along the flow with a cross-flow drag on its frontal area; a link lying along the flow
feels skin friction only, and at these speeds v0's rule would pull the robot in with ~2 N, past its 1 N
insertion drive. So the flow is split per link into the part normal to its axis, with cross-flow drag
``0.5 rho Cd (2 r l) |v_n| v_n`` (Cd = 1.2 as v0; a cylinder at Re ~ 3500, with the note's 3.4-4 mPa s),
and the part along it, with skin friction ``0.5 rho Cf (2 pi r l) |v_t| v_t`` (Cf = 0.01, assumed). A
link bent 30 deg across the aortic jet feels 25 mN at peak: for this 15 kPa robot the flow straightens a
bent tip at every beat (a tip bent in the aorta swings ~15 mm per beat at fixed actuation), which is the
vessel's disturbance.

The robot's contacts with the wall use solref 0.01 s and solimp 0.95-0.99 instead of MuJoCo's defaults,
under which a gram-scale link sinks ~3 mm per 0.1 N into a patch: the wall's compliance is then the
tissue's (the patch springs), not the contact solver's.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import mujoco
import numpy as np

from jedp.anatomies.registry import AnatomyEntry, knob_factory, register_anatomy
from jedp.anatomies.stomach_v1 import ENV_KWARGS_V1, ROBOT_V1
from jedp.sim.anatomy import Anatomy, GreenZone
from jedp.sim.physics import SimConfig
from jedp.sim.walls import WALL_CONAFFINITY, WALL_CONTYPE, TissueConfig, add_guide_tube, add_ring_patches

#: Every human length is multiplied by this (module docstring).
SCALE = 2.0
BRANCHES = ("upper", "lower")
_UP = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class VesselV1Config:
    """Aortic bifurcation geometry (scaled by ``SCALE``), wall mechanics, wall pulsation and pulsatile flow."""

    tissue: TissueConfig = field(
        default_factory=lambda: TissueConfig(
            young_modulus=3000.0, thickness_mm=1.5, patch_radius_mm=6.0, travel_mm=6.0, outward_travel_mm=4.0
        )
    )
    """Wall tissue: 6 mm patches that a pushing robot moves out by at most 4 mm (the tissue around the vessel
    stops it), so that the gaps between neighbours stay far narrower than the robot's 10 mm."""
    entry_offset_mm: float = 11.0
    """Distance of the sheath's axis from the aorta's axis at the inlet, towards -y (out of the bifurcation
    plane): with the robot's 5 mm radius, the shaft leaves the sheath touching the -y wall."""
    entry_tilt_deg: float = 3.0
    """Angle between the insertion axis (+x) and the aorta's axis, which turns towards +y, so that the inserted
    shaft heads into the -y wall it starts on."""
    bend_start_mm: float = 20.0
    """Where the lordotic bend starts, along the insertion axis from the sheath's end (mm)."""
    bend_radius_mm: float = 60.0
    """Radius, on the sheath's axis line, of the bend of the whole bifurcation out of its plane (towards +y):
    the aorta follows the lumbar lordosis and the iliacs go on curving into the pelvis (assumed; module
    docstring)."""
    bend_angle_deg: float = 60.0
    """How far the bend turns the vessel (0: a straight vessel)."""
    trunk_length_mm: float = 60.0
    """Aorta from the inlet (the sheath's end) to the end of its funnel."""
    funnel_length_mm: float = 30.0
    """Last stretch of the aorta over which its depth (out of the bifurcation plane) narrows to an iliac's, from
    the +y side."""
    trunk_radius_mm: float = 16.5 / 2 * SCALE
    """Aortic lumen radius (16.5 mm diameter, men)."""
    branch_radius_mm: float = 9.7 / 2 * SCALE
    """Common iliac lumen radius (9.7 mm diameter, men)."""
    bifurcation_angle_deg: float = 35.0
    """Angle between the two iliacs; each is half of it off the aorta's axis."""
    branch_length_mm: float = 140.0
    """Centreline length of each iliac from the point where the iliac centrelines meet; the targets lie in its
    last 40 % (at 130-155 mm of insertion). A straight-inserted tip reaches the open end at ~160 mm of
    insertion, where the drive's stroke stops here (``ROBOT_VESSEL_V1``)."""
    ring_spacing_mm: float = 12.0
    """Distance between wall rings along a centreline."""
    trunk_n_around: int = 16
    """Patches per aortic ring (12 would leave 1.7 mm gaps between patches pushed 4 mm out)."""
    branch_n_around: int = 12
    """Patches per iliac ring."""
    carina_length_mm: float = 40.0
    """Length of the rigid flow divider's faces from its apex (its end lies behind the medial patches)."""
    drop_margin_mm: float = 1.5
    """A patch is left out where its capsule would reach more than this far into another tube's lumen."""
    contact_solref: tuple[float, float] = (0.01, 1.0)
    """MuJoCo ``solref`` of the robot's contacts with the wall (time constant, damping ratio)."""
    contact_solimp: tuple[float, float, float, float, float] = (0.95, 0.99, 0.001, 0.5, 2.0)
    """MuJoCo ``solimp`` of the robot's contacts with the wall."""
    heart_rate_hz: float = 1.2
    """Cardiac frequency of the pulsation and the flow (72 bpm)."""
    systole_fraction: float = 0.35
    """Share of the cardiac cycle with forward flow and raised pressure (the sin^2 pulse)."""
    pulse_pressure_pa: float = 800.0
    """Peak of the pulsatile pressure pushing every patch outward (before ``peristalsis_scale``)."""
    trunk_peak_velocity_m_s: float = 1.2
    """Peak systolic blood speed in the aorta."""
    branch_peak_velocity_m_s: float = 0.8
    """Peak systolic blood speed in the iliacs."""
    blood_density: float = 1064.0
    """Blood density, kg/m^3."""
    normal_drag_coefficient: float = 1.2
    """Cross-flow drag coefficient of a link (on its projected area 2 r l)."""
    tangential_drag_coefficient: float = 0.01
    """Skin-friction coefficient of a link in axial flow (on its wetted area 2 pi r l)."""
    peristalsis_scale: float = 1.0
    """Multiplies the pulsatile pressure and the flow drag (the env kwarg name is shared with the stomach)."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.peristalsis_scale) and self.peristalsis_scale >= 0):
            raise ValueError(
                f"VesselV1Config.peristalsis_scale must be finite and >= 0, got {self.peristalsis_scale!r}"
            )
        if not 5.0 <= self.bifurcation_angle_deg <= 120.0:
            raise ValueError(
                f"VesselV1Config.bifurcation_angle_deg must lie in [5, 120], got {self.bifurcation_angle_deg!r}"
            )
        if not 0.0 < self.systole_fraction <= 1.0:
            raise ValueError(f"VesselV1Config.systole_fraction must lie in (0, 1], got {self.systole_fraction!r}")
        if not 0.0 < self.branch_radius_mm < self.trunk_radius_mm:
            raise ValueError(
                f"VesselV1Config.branch_radius_mm must lie in (0, trunk_radius_mm={self.trunk_radius_mm}), "
                f"got {self.branch_radius_mm!r}"
            )


class VesselV1(Anatomy):
    """An aorta along ``trunk_dir`` that splits into an upper (+z) and a lower (-z) common iliac.

    The lumen is the union of three tubes: the aorta (elliptical in its funnel) and the two iliacs, whose
    centrelines start on the aortic axis where their lateral walls meet the aorta's end. Each tube is
    lined with rings of patches, less the patches that would stand in another tube's lumen; a rigid wedge
    is the divider where it is too thin for patches.
    """

    name = "vessel_v1"
    initial_tip_x_mm = 4.0

    def __init__(self, cfg: VesselV1Config | None = None) -> None:
        super().__init__()
        self.cfg = c = cfg or VesselV1Config()
        self.motion_period_s = 1.0 / c.heart_rate_hz
        self.half_angle = math.radians(0.5 * c.bifurcation_angle_deg)
        self.inlet_mm = np.array([0.0, c.entry_offset_mm, 0.0])
        """Where the aorta's axis crosses the inlet plane (mm)."""
        tilt = math.radians(c.entry_tilt_deg)
        self.trunk_dir = np.array([math.cos(tilt), math.sin(tilt), 0.0])
        self.side_dir = np.cross(_UP, self.trunk_dir)
        """Out of the bifurcation plane, away from the flat wall the shaft rides on (+y)."""
        self.branch_dirs = {
            "upper": math.cos(self.half_angle) * self.trunk_dir + math.sin(self.half_angle) * _UP,
            "lower": math.cos(self.half_angle) * self.trunk_dir - math.sin(self.half_angle) * _UP,
        }
        # The iliac centrelines meet where their lateral walls reach the aorta's wall at its end, and lie in
        # the plane that keeps their -y wall in line with the aorta's: the wall has no step there.
        run = (c.trunk_radius_mm - c.branch_radius_mm / math.cos(self.half_angle)) / math.tan(self.half_angle)
        self.branch_origin_u_mm = c.trunk_length_mm - run
        self.branch_origin_mm = (
            self.inlet_mm
            + self.branch_origin_u_mm * self.trunk_dir
            - (c.trunk_radius_mm - c.branch_radius_mm) * self.side_dir
        )
        self.link_normal_area_m2 = 0.0  # a link's projected and wetted areas, known once the robot is attached
        self.link_wetted_area_m2 = 0.0
        self._bend_r = c.bend_radius_mm
        self._bend_theta = math.radians(c.bend_angle_deg)
        self._bend_a0 = c.bend_start_mm

    # ------------------------------------------------------------------ the bend
    # The vessel is laid out straight ("design" coordinates: the aorta along +x, the iliacs split in x-z) and
    # then bent about an axis parallel to z, towards +y: a cross-section at design x is carried rigidly, so
    # lumen radii and the bifurcation plane's geometry are kept; lengths are kept on the neutral line y = 0
    # (the sheath's axis) and scale by (R - y) / R off it.
    def bend_angle(self, x_mm: np.ndarray | float) -> np.ndarray:
        """How far the bend has turned the vessel at design coordinate ``x`` (rad)."""
        if self._bend_theta == 0.0:
            return np.zeros_like(np.asarray(x_mm, dtype=float))
        return np.clip((np.asarray(x_mm, dtype=float) - self._bend_a0) / self._bend_r, 0.0, self._bend_theta)

    @staticmethod
    def _rotate(v: np.ndarray, phi: np.ndarray) -> np.ndarray:
        """Vectors ``(..., 3)`` turned by ``phi`` about +z."""
        v = np.asarray(v, dtype=float)
        c, s = np.cos(phi), np.sin(phi)
        return np.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1], v[..., 2]], axis=-1)

    def to_world_mm(self, p_mm: np.ndarray) -> np.ndarray:
        """World position of design points ``(..., 3)`` (mm)."""
        p = np.asarray(p_mm, dtype=float)
        if self._bend_theta == 0.0:
            return p.copy()
        r, a0, th = self._bend_r, self._bend_a0, self._bend_theta
        x, y, z = p[..., 0], p[..., 1], p[..., 2]
        phi = self.bend_angle(x)
        before = np.minimum(x - a0, 0.0)
        after = np.maximum(x - a0 - r * th, 0.0)
        wx = a0 + (r - y) * np.sin(phi) + before + after * np.cos(phi)
        wy = r + (y - r) * np.cos(phi) + after * np.sin(phi)
        return np.stack([wx, wy, z], axis=-1)

    def to_design_mm(self, q_mm: np.ndarray) -> np.ndarray:
        """Design coordinates of world points ``(..., 3)`` (mm): the inverse of ``to_world_mm``."""
        q = np.asarray(q_mm, dtype=float)
        if self._bend_theta == 0.0:
            return q.copy()
        r, a0, th = self._bend_r, self._bend_a0, self._bend_theta
        vx, vy, z = q[..., 0] - a0, q[..., 1] - r, q[..., 2]
        phi = np.arctan2(vx, -vy)
        rho = np.hypot(vx, vy)
        # Past the bend: the straight part after it, from the bent axis' end along the turned axes.
        t = np.array([math.cos(th), math.sin(th)])
        n = np.array([-math.sin(th), math.cos(th)])
        dx, dy = vx - r * math.sin(th), vy + r * math.cos(th)
        x = np.where(phi <= 0.0, q[..., 0], np.where(phi >= th, a0 + r * th + dx * t[0] + dy * t[1], a0 + r * phi))
        y = np.where(phi <= 0.0, q[..., 1], np.where(phi >= th, dx * n[0] + dy * n[1], r - rho))
        return np.stack([x, y, z], axis=-1)

    def to_world_dir(self, p_mm: np.ndarray, v: np.ndarray) -> np.ndarray:
        """World direction of design vectors ``v`` at design points ``p_mm``."""
        return self._rotate(v, self.bend_angle(np.asarray(p_mm, dtype=float)[..., 0]))

    def attach_robot(self, robot) -> None:
        self.link_normal_area_m2 = 2.0 * robot.radius_m * robot.link_length_m
        self.link_wetted_area_m2 = 2.0 * math.pi * robot.radius_m * robot.link_length_m

    # ------------------------------------------------------------------ geometry
    def axial_mm(self, p_mm: np.ndarray) -> np.ndarray:
        """Distance of world points ``(..., 3)`` along the aorta's (bent) axis from the inlet (mm)."""
        return self._axial(self.to_design_mm(p_mm))

    def _axial(self, p_mm: np.ndarray) -> np.ndarray:
        """Distance of design points ``(..., 3)`` along the aorta's axis from the inlet (mm)."""
        return (np.asarray(p_mm, dtype=float) - self.inlet_mm) @ self.trunk_dir

    def trunk_section(self, u_mm: float) -> tuple[np.ndarray, float, float]:
        """The aorta's lumen ``u`` from the inlet: its centre (mm), in-plane (z) and out-of-plane semi-axes.

        In the funnel the out-of-plane semi-axis narrows to an iliac's radius from the +y side only: the
        -y wall, which the shaft rides on, runs straight on into the iliacs.
        """
        c = self.cfg
        v = min(max((u_mm - (c.trunk_length_mm - c.funnel_length_mm)) / c.funnel_length_mm, 0.0), 1.0)
        ay = c.trunk_radius_mm + (c.branch_radius_mm - c.trunk_radius_mm) * v * v * (3.0 - 2.0 * v)
        center = self.inlet_mm + u_mm * self.trunk_dir - (c.trunk_radius_mm - ay) * self.side_dir
        return center, c.trunk_radius_mm, ay

    def _trunk_depth_mm(self, p_mm: np.ndarray) -> float:
        """How far a design point lies inside the aorta's lumen (negative: outside)."""
        u = float(self._axial(p_mm))
        if not 0.0 <= u <= self.cfg.trunk_length_mm:
            return -math.inf
        center, az, ay = self.trunk_section(u)
        q = np.asarray(p_mm) - center
        z, y = float(q[2]), float(q @ self.side_dir)
        rho = math.hypot(z, y)
        if rho < 1e-9:
            return ay
        return 1.0 / math.hypot(z / rho / az, y / rho / ay) - rho

    def _branch_depth_mm(self, p_mm: np.ndarray, label: str) -> float:
        """How far a design point lies inside an iliac's lumen (negative: outside)."""
        d = self.branch_dirs[label]
        q = np.asarray(p_mm) - self.branch_origin_mm
        s = float(q @ d)
        if not 0.0 <= s <= self.cfg.branch_length_mm:
            return -math.inf
        return self.cfg.branch_radius_mm - float(np.linalg.norm(q - s * d))

    def lumen_depth_mm(self, p_mm: np.ndarray) -> float:
        """How far a world point lies inside the vessel's lumen (negative: outside; -inf past the modelled ends)."""
        q = self.to_design_mm(p_mm)
        return max(self._trunk_depth_mm(q), *(self._branch_depth_mm(q, b) for b in BRANCHES))

    def _branch_point(self, label: str, s_mm: float) -> np.ndarray:
        """Design point of an iliac's centreline ``s`` from where the iliac centrelines meet."""
        return self.branch_origin_mm + s_mm * self.branch_dirs[label]

    def branch_centerline_mm(self, label: str, s_mm: float) -> np.ndarray:
        """World point of an iliac's centreline ``s`` from where the iliac centrelines meet."""
        return self.to_world_mm(self._branch_point(label, s_mm))

    def branch_arc_mm(self, p_mm: np.ndarray, label: str) -> float:
        """How far along an iliac's centreline (from where the centrelines meet) a world point lies (mm)."""
        return self._branch_arc(self.to_design_mm(p_mm), label)

    def _branch_arc(self, q_mm: np.ndarray, label: str) -> float:
        """``branch_arc_mm`` of a design point."""
        return float((q_mm - self.branch_origin_mm) @ self.branch_dirs[label])

    @property
    def carina_apex_arc_mm(self) -> float:
        """How far along either iliac's centreline the carina's apex lies (mm)."""
        return self.cfg.branch_radius_mm / math.tan(self.half_angle)

    @property
    def carina_apex_mm(self) -> np.ndarray:
        """Where the two iliacs' medial walls meet, in the bifurcation plane (design coordinates)."""
        r, a = self.cfg.branch_radius_mm, self.half_angle
        lateral = -math.sin(a) * self.trunk_dir + math.cos(a) * _UP
        return self._branch_point("upper", self.carina_apex_arc_mm) - r * lateral

    # ------------------------------------------------------------------ build
    def _wall_contact(self, geom: mujoco.MjsGeom) -> None:
        """The wall's contact parameters; priority makes them the ones used against the robot."""
        geom.priority = 1
        geom.solref = list(self.cfg.contact_solref)
        geom.solimp = list(self.cfg.contact_solimp)

    def _ring(
        self,
        spec: mujoco.MjSpec,
        prefix: str,
        *,
        center_mm: np.ndarray,
        tangent: np.ndarray,
        outward: np.ndarray,
        radius_fn: Callable[[float], float],
        n_around: int,
        arc_mm: float,
        spacing_mm: float,
        group: int,
        others: list[Callable[[np.ndarray], float]],
    ) -> None:
        """One ring of patches, less those whose capsule would reach into another tube's lumen (``others``)."""
        c = self.cfg
        pr = c.tissue.patch_radius_mm
        # The patch frames of add_ring_patches, to test each capsule's axis (its ends and middle).
        t = tangent / np.linalg.norm(tangent)
        n0 = outward - np.dot(outward, t) * t
        n0 /= np.linalg.norm(n0)
        b0 = np.cross(t, n0)
        drop = []
        for j in range(n_around):
            ang = 2.0 * math.pi * j / n_around
            axis_mm = center_mm + (math.cos(ang) * n0 + math.sin(ang) * b0) * (radius_fn(ang) + pr)
            reach = max(f(axis_mm + k * 0.5 * spacing_mm * t) for f in others for k in (-1.0, 0.0, 1.0)) + pr
            if reach > c.drop_margin_mm:
                drop.append(j)
        if len(drop) == n_around:
            return
        first = len(self.patches.joint_names)
        # The ring is laid out in design coordinates and carried rigidly by the bend at its centre.
        add_ring_patches(
            spec,
            self.patches,
            c.tissue,
            prefix=prefix,
            center_m=self.to_world_mm(center_mm) * 1e-3,
            tangent=self.to_world_dir(center_mm, t),
            outward=self.to_world_dir(center_mm, n0),
            radius_fn=radius_fn,
            n_around=n_around,
            arc_mm=arc_mm,
            spacing_mm=spacing_mm,
            group=group,
            rgba=(0.8, 0.25, 0.25, 0.3),
        )
        # add_ring_patches builds whole rings: remove the dropped patches again, from the spec and the PatchSet.
        p = self.patches
        for j in reversed(drop):
            spec.delete(spec.body(f"{prefix}_{j}"))
            for values in (p.joint_names, p.geom_names, p.arc_mm, p.angle, p.group, p.stiffness):
                del values[first + j]
        for name in p.joint_names[first:]:
            self._wall_contact(spec.body(name.removesuffix("_slide")).first_geom())

    def _add_inlet_plate(self, spec: mujoco.MjSpec) -> None:
        """A rigid plate around the sheath's end where the modelled aorta begins.

        The aorta goes on upstream; the plate only keeps a buckling robot from folding back out of the model
        between the sheath and the aortic wall. Four boxes leave a square hole for the sheath.
        """
        c = self.cfg
        hole = 10.0  # mm: the sheath's rods end 10 mm off its axis
        reach = c.trunk_radius_mm + 2.0 * c.tissue.patch_radius_mm
        y_lo, y_hi = min(-hole - 1.0, c.entry_offset_mm - reach), c.entry_offset_mm + reach
        for name, (y0, y1), (z0, z1) in (
            ("inlet_top", (y_lo, y_hi), (hole, reach)),
            ("inlet_bottom", (y_lo, y_hi), (-reach, -hole)),
            ("inlet_left", (hole, y_hi), (-hole, hole)),
            ("inlet_right", (y_lo, -hole), (-hole, hole)),
        ):
            spec.worldbody.add_geom(
                name=name,
                type=mujoco.mjtGeom.mjGEOM_BOX,
                pos=np.array([-4.0, 0.5 * (y0 + y1), 0.5 * (z0 + z1)]) * 1e-3,
                size=np.array([1.0, 0.5 * (y1 - y0), 0.5 * (z1 - z0)]) * 1e-3,
                contype=WALL_CONTYPE,
                conaffinity=WALL_CONAFFINITY,
                friction=[0.05, 0.005, 0.0001],
                rgba=[0.6, 0.6, 0.65, 0.2],
            )

    def _add_carina(self, spec: mujoco.MjSpec) -> None:
        """The flow divider near its apex: a rigid wedge whose faces are the iliacs' medial walls in the
        bifurcation plane. There the divider is thinner than a patch, so the medial patches stand back (``_ring``)
        until it is thick enough, and the wedge closes the wall in between."""
        c = self.cfg
        apex = self.carina_apex_mm
        width = c.branch_radius_mm + c.tissue.patch_radius_mm
        verts = []
        for y in (-width, width):
            edge = apex + y * self.side_dir
            verts += [edge, *(edge + c.carina_length_mm * self.branch_dirs[b] for b in BRANCHES)]
        verts = self.to_world_mm(np.array(verts))
        spec.add_mesh(name="carina", uservert=(verts * 1e-3).ravel().tolist())
        geom = spec.worldbody.add_geom(
            name="carina",
            type=mujoco.mjtGeom.mjGEOM_MESH,
            meshname="carina",
            contype=WALL_CONTYPE,
            conaffinity=WALL_CONAFFINITY,
            friction=[c.tissue.friction, 0.005, 0.0001],
            rgba=[0.7, 0.2, 0.2, 0.5],
        )
        self._wall_contact(geom)

    def build(self, spec: mujoco.MjSpec) -> None:
        c = self.cfg
        add_guide_tube(
            spec,
            name="sheath",
            start_m=np.array([-0.30, 0.0, 0.0]),
            end_m=np.array([-0.002, 0.0, 0.0]),
            inner_radius_mm=6.0,
        )
        self._add_inlet_plate(spec)
        branch_depth = {b: (lambda p, b=b: self._branch_depth_mm(p, b)) for b in BRANCHES}
        n_trunk = int(round(c.trunk_length_mm / c.ring_spacing_mm))
        spacing = c.trunk_length_mm / n_trunk
        for i in range(n_trunk):
            u = (i + 0.5) * spacing
            center, az, ay = self.trunk_section(u)
            self._ring(
                spec,
                f"trunk_r{i}",
                center_mm=center,
                tangent=self.trunk_dir,
                outward=_UP,
                # Angle 0 is +z (in the bifurcation plane), pi/2 is -y: the funnel's ellipse.
                radius_fn=lambda ang, az=az, ay=ay: 1.0 / math.hypot(math.cos(ang) / az, math.sin(ang) / ay),
                n_around=c.trunk_n_around,
                arc_mm=u,
                spacing_mm=spacing,
                group=0,
                others=list(branch_depth.values()),
            )
        # The iliacs' rings start at the aorta's end (before it they would stand in the aorta's lumen).
        s0 = float((self.trunk_section(c.trunk_length_mm)[0] - self.branch_origin_mm) @ self.branch_dirs["upper"])
        n_branch = int(round((c.branch_length_mm - s0) / c.ring_spacing_mm))
        spacing = (c.branch_length_mm - s0) / n_branch
        for g, label in enumerate(BRANCHES, start=1):
            others = [self._trunk_depth_mm, *(f for b, f in branch_depth.items() if b != label)]
            for i in range(n_branch):
                s = s0 + (i + 0.5) * spacing
                self._ring(
                    spec,
                    f"{label}_r{i}",
                    center_mm=self._branch_point(label, s),
                    tangent=self.branch_dirs[label],
                    outward=_UP if label == "upper" else -_UP,  # angle 0: the lateral wall
                    radius_fn=lambda ang: c.branch_radius_mm,
                    n_around=c.branch_n_around,
                    arc_mm=self.branch_origin_u_mm + s,
                    spacing_mm=spacing,
                    group=g,
                    others=others,
                )
        self._add_carina(spec)
        self.add_green_zone_sites(spec, alpha=0.15)

    # ------------------------------------------------------------------ motion
    def pulse(self, t_s: float | np.ndarray) -> float | np.ndarray:
        """Cardiac waveform in [0, 1]: a sin^2 pulse over the systolic share of each cycle, zero in diastole."""
        c = self.cfg
        phase = np.mod(c.heart_rate_hz * np.asarray(t_s, dtype=float), 1.0) / c.systole_fraction
        return np.where(phase < 1.0, np.sin(math.pi * np.minimum(phase, 1.0)) ** 2, 0.0)

    def wall_motion_basis_m(self) -> np.ndarray:
        # Force-defined: the pressure moves a free patch outward by p h / E_t (negative: outward).
        c = self.cfg
        free_mm = c.peristalsis_scale * c.pulse_pressure_pa * c.tissue.thickness_mm / c.tissue.young_modulus
        return np.full((1, len(self.patches.joint_names)), -free_mm * 1e-3)

    def wall_motion_signals(self, t_s: float | np.ndarray) -> np.ndarray:
        return np.asarray(self.pulse(t_s))[..., None]

    def peak_flow_m_s(self, p_mm: np.ndarray) -> np.ndarray:
        """Peak systolic blood velocity (m/s) at points ``(n, 3)``: zero in the sheath."""
        c = self.cfg
        q = self.to_design_mm(p_mm)
        u = self._axial(q)
        v = np.tile(self.trunk_dir * c.trunk_peak_velocity_m_s, (len(q), 1))
        past = u > c.trunk_length_mm
        v[past & (q[:, 2] >= 0)] = self.branch_dirs["upper"] * c.branch_peak_velocity_m_s
        v[past & (q[:, 2] < 0)] = self.branch_dirs["lower"] * c.branch_peak_velocity_m_s
        v[u <= 0] = 0.0
        return self.to_world_dir(q, v)

    def link_forces_n(self, t_s: float | np.ndarray, link_pos_m: np.ndarray) -> np.ndarray | None:
        c = self.cfg
        if c.peristalsis_scale == 0:
            return None
        # Each link's axis from the body origins (the last link continues its neighbour's direction).
        axes = np.diff(link_pos_m, axis=0)
        axes = np.vstack([axes, axes[-1:]])
        # Before the first forward pass every link sits at the origin (and outside the flow).
        axes /= np.maximum(np.linalg.norm(axes, axis=1, keepdims=True), 1e-12)
        v = self.peak_flow_m_s(link_pos_m * 1e3)
        v_t = np.sum(v * axes, axis=1, keepdims=True) * axes
        v_n = v - v_t
        normal = c.normal_drag_coefficient * self.link_normal_area_m2
        along = c.tangential_drag_coefficient * self.link_wetted_area_m2
        peak = 0.5 * c.blood_density * np.linalg.norm(v_n, axis=1, keepdims=True) * v_n * normal
        peak += 0.5 * c.blood_density * np.linalg.norm(v_t, axis=1, keepdims=True) * v_t * along
        # Drag goes with the speed squared: v(t) = v_peak w(t).
        w = np.asarray(self.pulse(t_s))[..., None, None]
        return c.peristalsis_scale * w * w * peak

    @property
    def green_zones(self) -> tuple[GreenZone, ...]:
        # The last third of each iliac, whose wall the tip reaches after following the branch.
        c = self.cfg
        return tuple(
            GreenZone(
                center_mm=tuple(float(x) for x in self.branch_centerline_mm(label, c.branch_length_mm - 28.0)),
                radius_mm=30.0,
                branch=label,
            )
            for label in BRANCHES
        )

    def branch_of(self, p_mm: np.ndarray) -> str | None:
        q = self.to_design_mm(p_mm)
        if float(self._axial(q)) <= self.cfg.trunk_length_mm:
            return None
        return "upper" if q[2] >= 0 else "lower"


make_vessel_v1 = knob_factory(VesselV1, VesselV1Config)


def scripted_actuation(rng: np.random.Generator) -> list[np.ndarray]:
    """Insert to the aorta's funnel, steer towards a branch, then advance along it with the tip bent onto its wall.

    Under the flow the tip does not always enter the branch it is steered to; the generator labels each
    target with the branch it ends in and balances the lists.
    """
    cable = 1 if rng.random() < 0.5 else 3  # C2 bends towards +z (upper), C4 towards -z (lower)
    first = rng.uniform(40.0, 60.0)
    steer = np.zeros(5)
    steer[cable] = rng.uniform(2.5, 5.0)
    steer[rng.choice([0, 2])] = rng.uniform(0.0, 2.0)  # a sideways pull spreads targets around the lumen
    steer[4] = first
    final = steer.copy()
    # A strong final bend presses the tip's front onto the iliac's wall, within 2 mm of it.
    final[cable] = rng.uniform(3.5, 6.0)
    final[4] = rng.uniform(115.0, 165.0)
    return [np.array([0.0, 0.0, 0.0, 0.0, first]), steer, final]


#: Stomach-v1's robot, its drive's stroke stopped at 165 mm: the tip would leave the model past the iliacs'
#: open ends (measured: a tip steered into an iliac leaves it at ~155-160 mm with 120 mm iliacs, so they are
#: 140 mm long). The deepest target needs 165 mm.
ROBOT_VESSEL_V1 = replace(ROBOT_V1, insertion_max_mm=165.0)

ENTRY = register_anatomy(
    AnatomyEntry(
        name="vessel_v1",
        env_id="JEDP/Vessel-v1",
        make=make_vessel_v1,
        # 150 decisions of 60 ms (9 s): at 2 mm of insertion per decision the deepest target (165 mm of
        # insertion) takes 83 decisions, leaving ~67 to steer; the same horizon as Stomach-v1.
        max_episode_steps=150,
        insertion_max_mm=ROBOT_VESSEL_V1.insertion_max_mm,
        robot=ROBOT_VESSEL_V1,
        env_kwargs={**ENV_KWARGS_V1, "sim": SimConfig(wall_pairs=True)},
        scripted_actuation=scripted_actuation,
        min_target_separation_mm=5.0,
        targets_on_wall_mm=2.0,
        targets_file="vessel_v1.json",
        hyperparams="JEDP/Vessel-v0",
        branches=BRANCHES,
        tissue_young_modulus=VesselV1Config().tissue.young_modulus,
    )
)
