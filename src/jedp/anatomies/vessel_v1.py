"""The vessel of ``JEDP/Vessel-v1``: an aortic bifurcation scaled to Stomach-v1's robot, with pulsatile flow.

v0's vessel is a trunk and two branches sized for v0's 150 mm robot. v1 is built on Stomach-v1's principles,
for Stomach-v1's robot (``ROBOT_V1``, so that a stomach policy can be fine-tuned here): sourced dimensions
scaled by one stated factor, a compliant wall that pulsates under a pressure, blood flow that drags on
every link, and targets on the wall near the ends of both iliacs.

Geometry (world frame: the robot enters along +x from a sheath ending at the origin; the bifurcation plane
is parallel to x-z, "upper" iliac +z, "lower" -z, as in v0), each number with its source
(``../shared/notes/anatomy-facts.md``, "Aortic bifurcation"). **Every human length is scaled x 2.0**
(``SCALE``): the robot is 10 mm thick and a 9.7 mm iliac cannot take it. At x 1.6 (a 15.5 mm iliac) the
tip's front came within 2 mm of the iliac's wall in only one of five full-pull poses tried, too few for
targets on the wall; at x 2.0 it does so at 3.5-6 mm of pull. Angles and the iliac : aortic diameter ratio
(0.59) are kept.

- **infrarenal aorta**: lumen diameter 16.5 mm (men; women 14.5) -> 33 mm. Source: CT (Ann Vasc Surg,
  2019). Modelled over its last 80 mm, as the robot needs (the renal arteries are not modelled).
- **funnel**: over the aorta's last 30 mm its depth out of the bifurcation plane narrows to an iliac's
  from the +y side only, so that its -y wall runs straight on into both iliacs and its in-plane walls
  meet theirs without a step (assumed shape; the note gives none).
- **common iliacs**: lumen diameter 9.7 mm (men; women 8.5) -> 19.4 mm. Source: as the aorta. 100 mm
  long from where their centrelines meet (~70 mm past the carina), as the robot needs: the targets lie
  in their last 40 %, at 125-154 mm of insertion.
- **bifurcation angle**: 35 deg between the iliacs, 17.5 deg each off the aortic axis. Source: 35 +- 11
  deg (range 10-61) in the note; its left/right asymmetry of ~15 deg is not modelled.
- **carina** (flow divider): a rigid wedge whose faces are the iliacs' medial walls, where the divider is
  thinner than a 12 mm patch (the first 20-30 mm past the apex); wall patches elsewhere.
- **entry**: the sheath's axis runs 11 mm off the aorta's (towards -y) and 3 deg off its direction, so
  that the shaft leaves the sheath touching the -y wall, as a catheter lies on a vessel wall rather than
  down its centreline (assumed placement). A rigid plate around the sheath closes the model's upstream end.
- **wall**: patch springs ``k = E_t A / h`` with E_t = 3000 Pa (the paper's SOFA tissue, as Stomach-v1, so
  that Table II's 1500 Pa halves it) and h = 1.5 mm, chosen so that a free wall's radial compliance
  equals a thin-walled tube's of pressure-strain modulus ``Ep = E_t r / h``: 33 kPa in the aorta, 19 kPa
  in the iliacs, inside the note's 18-117 kPa.

**Contact is weaker than in Stomach-v1.** This 15 kPa shaft does not stay on the aortic wall: it bends
where it leaves the sheath and runs straight on, and in systole the flow turns it along the streamlines.
A passive link touches the vessel's wall (not the sheath) in ~10 of 80 steps of straight insertion, once
the shaft reaches the funnel; in the resolved-rate controller's episodes the passive shaft is in contact
mostly with the sheath's end (``benchmarks/results/condition_sensitivity_vessel_v1.md``). Tried and
dropped, with no more wall contact: a steeper entry (10-22 deg), an aorta bent 20-45 deg out of the
bifurcation plane (lumbar lordosis), an entry pressed into the wall (contact at the inlet only).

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
    trunk_length_mm: float = 80.0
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
    branch_length_mm: float = 100.0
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

    def attach_robot(self, robot) -> None:
        self.link_normal_area_m2 = 2.0 * robot.radius_m * robot.link_length_m
        self.link_wetted_area_m2 = 2.0 * math.pi * robot.radius_m * robot.link_length_m

    # ------------------------------------------------------------------ geometry
    def axial_mm(self, p_mm: np.ndarray) -> np.ndarray:
        """Distance of points ``(..., 3)`` along the aorta's axis from the inlet (mm)."""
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
        """How far a point lies inside the aorta's lumen (negative: outside)."""
        u = float(self.axial_mm(p_mm))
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
        """How far a point lies inside an iliac's lumen (negative: outside)."""
        d = self.branch_dirs[label]
        q = np.asarray(p_mm) - self.branch_origin_mm
        s = float(q @ d)
        if not 0.0 <= s <= self.cfg.branch_length_mm:
            return -math.inf
        return self.cfg.branch_radius_mm - float(np.linalg.norm(q - s * d))

    def lumen_depth_mm(self, p_mm: np.ndarray) -> float:
        """How far a point lies inside the vessel's lumen (negative: outside; -inf past the modelled ends)."""
        return max(self._trunk_depth_mm(p_mm), *(self._branch_depth_mm(p_mm, b) for b in BRANCHES))

    def branch_centerline_mm(self, label: str, s_mm: float) -> np.ndarray:
        """Point of an iliac's centreline ``s`` from where the iliac centrelines meet."""
        return self.branch_origin_mm + s_mm * self.branch_dirs[label]

    @property
    def carina_apex_mm(self) -> np.ndarray:
        """Where the two iliacs' medial walls meet, in the bifurcation plane."""
        r, a = self.cfg.branch_radius_mm, self.half_angle
        lateral = -math.sin(a) * self.trunk_dir + math.cos(a) * _UP
        return self.branch_centerline_mm("upper", r / math.tan(a)) - r * lateral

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
        add_ring_patches(
            spec,
            self.patches,
            c.tissue,
            prefix=prefix,
            center_m=center_mm * 1e-3,
            tangent=t,
            outward=n0,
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
            for values in (p.joint_names, p.arc_mm, p.angle, p.group, p.stiffness):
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
        spec.add_mesh(name="carina", uservert=(np.array(verts) * 1e-3).ravel().tolist())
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
                    center_mm=self.branch_centerline_mm(label, s),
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
        u = self.axial_mm(p_mm)
        v = np.tile(self.trunk_dir * c.trunk_peak_velocity_m_s, (len(p_mm), 1))
        past = u > c.trunk_length_mm
        v[past & (p_mm[:, 2] >= 0)] = self.branch_dirs["upper"] * c.branch_peak_velocity_m_s
        v[past & (p_mm[:, 2] < 0)] = self.branch_dirs["lower"] * c.branch_peak_velocity_m_s
        v[u <= 0] = 0.0
        return v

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
                center_mm=tuple(float(x) for x in self.branch_centerline_mm(label, c.branch_length_mm - 18.0)),
                radius_mm=16.0,
                branch=label,
            )
            for label in BRANCHES
        )

    def branch_of(self, p_mm: np.ndarray) -> str | None:
        if float(self.axial_mm(p_mm)) <= self.cfg.trunk_length_mm:
            return None
        return "upper" if p_mm[2] >= 0 else "lower"


make_vessel_v1 = knob_factory(VesselV1, VesselV1Config)


def scripted_actuation(rng: np.random.Generator) -> list[np.ndarray]:
    """Insert to the aorta's funnel, steer towards a branch, then advance along it with the tip bent onto its wall.

    Under the flow the tip does not always enter the branch it is steered to; the generator labels each
    target with the branch it ends in and balances the lists.
    """
    cable = 1 if rng.random() < 0.5 else 3  # C2 bends towards +z (upper), C4 towards -z (lower)
    first = rng.uniform(55.0, 70.0)
    steer = np.zeros(5)
    steer[cable] = rng.uniform(2.5, 5.0)
    steer[rng.choice([0, 2])] = rng.uniform(0.0, 2.0)  # a sideways pull spreads targets around the lumen
    steer[4] = first
    final = steer.copy()
    # A strong final bend presses the tip's front onto the iliac's wall, within 2 mm of it.
    final[cable] = rng.uniform(3.5, 6.0)
    final[4] = rng.uniform(130.0, 165.0)
    return [np.array([0.0, 0.0, 0.0, 0.0, first]), steer, final]


#: Stomach-v1's robot, its drive's stroke stopped at 160 mm: the tip would leave the model past the iliacs'
#: open ends (measured: a straight insertion leaves at 160 mm). The deepest target needs 154 mm.
ROBOT_VESSEL_V1 = replace(ROBOT_V1, insertion_max_mm=160.0)

ENTRY = register_anatomy(
    AnatomyEntry(
        name="vessel_v1",
        env_id="JEDP/Vessel-v1",
        make=make_vessel_v1,
        # 150 decisions of 60 ms (9 s): at 2 mm of insertion per decision the deepest target (158 mm of
        # insertion) takes 79 decisions, leaving ~70 to steer; the same horizon as Stomach-v1.
        max_episode_steps=150,
        insertion_max_mm=ROBOT_VESSEL_V1.insertion_max_mm,
        robot=ROBOT_VESSEL_V1,
        env_kwargs=ENV_KWARGS_V1,
        scripted_actuation=scripted_actuation,
        min_target_separation_mm=5.0,
        targets_on_wall_mm=2.0,
        targets_file="vessel_v1.json",
        hyperparams="JEDP/Vessel-v0",
        branches=BRANCHES,
        tissue_young_modulus=VesselV1Config().tissue.young_modulus,
    )
)
