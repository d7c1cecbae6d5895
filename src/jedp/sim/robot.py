"""The tendon-driven deformable endoscope, built in code with ``mujoco.MjSpec``.

Layout (robot frame: x = entry axis, the robot points along +x when straight)::

    carriage --slide M-- link_0 -- link_1 -- ... -- link_{N-1} [tip]
                         |<----- passive (>= 85 %) ----->|<- bending ->|

* Each link is a capsule of radius ``radius_mm``. Consecutive links are joined by two orthogonal bending
  hinges (about y and z) whose stiffness follows beam theory (``k = E I / l``, see ``materials``), and,
  when ``model_torsion`` is on, a torsion hinge about x (``k = G J / l``).
* Viscous joint damping ``c = viscous_time_s * k`` models the viscoelastic material (Kelvin-Voigt): a
  bent joint relaxes with time constant ``viscous_time_s``.
* Four cables C1..C4 run at ``tendon_offset_mm`` from the backbone at 0°, 90°, 180°, 270° around x
  (C1 on +y, C2 on +z, C3 on -y, C4 on -z), through one site per link of the bending section, anchored
  on the last passive link. Each cable is a pull-only position servo on its tendon length.
* The insertion M is a slide joint of the carriage along x, driven by a position servo.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from jedp.sim import materials

#: Angular position of each cable around the backbone (radians about +x, from +y towards +z).
CABLE_ANGLES = (0.0, 0.5 * math.pi, math.pi, 1.5 * math.pi)
CABLE_NAMES = ("C1", "C2", "C3", "C4")
#: Index of the antagonist of each cable (C1<->C3, C2<->C4).
ANTAGONIST = (2, 3, 0, 1)

ROBOT_CONTYPE = 1
ROBOT_CONAFFINITY = 2


@dataclass(frozen=True)
class RobotConfig:
    """Geometry, material and actuation of the endoscope. Lengths in mm, as users think of them."""

    n_links: int = 20
    """Number of rigid links in the backbone chain (the discretization of the continuum)."""
    length_mm: float = 150.0
    """Length of the deformable part of the robot."""
    radius_mm: float = 5.0
    """Outer radius of the robot (a 10 mm endoscope)."""
    young_modulus: float = 15000.0
    """Young's modulus in Pa (= the paper's value in SOFA's mm·g·s units, i.e. 15 kPa)."""
    poisson_ratio: float = 0.3
    """Poisson ratio; sets the shear modulus of the torsion springs."""
    model_torsion: bool = False
    """Add a torsion hinge per joint. Off by default: cables at symmetric offsets exert no axial
    torque, and torsion is ~1.3x stiffer than bending, so it adds cost for little effect."""
    viscous_time_s: float = 0.02
    """Kelvin-Voigt relaxation time: joint damping = viscous_time_s * stiffness."""
    density: float = 1100.0
    """Material density in kg/m^3 (silicone-like)."""
    bending_fraction: float = 0.15
    """Fraction of the length that is the tendon-actuated distal bending section (<= 0.15)."""
    tendon_offset_mm: float = 4.0
    """Radial distance of the cables from the backbone axis."""
    cable_kp: float = 100.0
    """Cable servo stiffness (N/m of tendon length error)."""
    cable_max_force: float = 0.6
    """Largest cable tension (N); cables can only pull. Full bend at 25 kPa needs about 0.2 N."""
    cable_speed_mm_s: float = 20.0
    """Top speed of a cable motor; set-points slew towards the command at this rate."""
    cable_slack_mm: float = 1.0
    """Extra slack paid out on a released cable so antagonists do not fight."""
    cable_max_mm: float = 6.0
    """Largest tendon displacement (pull) per cable."""
    insertion_max_mm: float = 60.0
    """Largest insertion depth of the carriage."""
    insertion_kp: float = 1000.0
    """Insertion servo stiffness (N/m)."""
    insertion_max_force: float = 1.0
    """Largest insertion force (N)."""
    insertion_speed_mm_s: float = 40.0
    """Top speed of the insertion drive."""
    insertion_damping: float = 10.0
    """Insertion slide damping (N·s/m): the carriage is driven by a geared motor."""
    friction: float = 0.1
    """Sliding friction coefficient of the robot skin (the SOFA scene uses 0.1)."""

    def __post_init__(self) -> None:
        fin = math.isfinite
        # (field, rule, ok): one message per violated field, naming the field, the rule and the value.
        checks = (
            ("n_links", "be >= 4", self.n_links >= 4),
            ("length_mm", "be > 0 and finite", fin(self.length_mm) and self.length_mm > 0),
            ("radius_mm", "be > 0 and finite", fin(self.radius_mm) and self.radius_mm > 0),
            ("young_modulus", "be > 0 and finite", fin(self.young_modulus) and self.young_modulus > 0),
            ("poisson_ratio", "lie in [0, 0.5)", 0.0 <= self.poisson_ratio < 0.5),
            ("bending_fraction", "lie in (0, 0.15]", 0.0 < self.bending_fraction <= 0.15),
            (
                "tendon_offset_mm",
                f"lie in (0, radius_mm={self.radius_mm!r})",
                0.0 < self.tendon_offset_mm < self.radius_mm,
            ),
            ("viscous_time_s", "be > 0 and finite", fin(self.viscous_time_s) and self.viscous_time_s > 0),
            ("density", "be > 0 and finite", fin(self.density) and self.density > 0),
            ("cable_max_mm", "be > 0 and finite", fin(self.cable_max_mm) and self.cable_max_mm > 0),
            ("insertion_max_mm", "be > 0 and finite", fin(self.insertion_max_mm) and self.insertion_max_mm > 0),
        )
        bad = [f"RobotConfig.{name} must {rule}, got {getattr(self, name)!r}" for name, rule, ok in checks if not ok]
        if bad:
            raise ValueError("; ".join(bad))
        if self.n_bending_links < 1:
            raise ValueError(
                f"RobotConfig.bending_fraction={self.bending_fraction!r} x n_links={self.n_links!r} leaves the"
                " bending section without a link (needs n_links * bending_fraction >= 1)"
            )

    @property
    def link_length_m(self) -> float:
        return self.length_mm * 1e-3 / self.n_links

    @property
    def radius_m(self) -> float:
        return self.radius_mm * 1e-3

    @property
    def n_bending_links(self) -> int:
        """Links of the distal bending section (rounded down so that it stays <= bending_fraction)."""
        return int(math.floor(self.n_links * self.bending_fraction + 1e-9))

    @property
    def bending_k(self) -> float:
        return materials.bending_stiffness(self.young_modulus, self.radius_m, self.link_length_m)

    @property
    def torsion_k(self) -> float:
        return materials.torsional_stiffness(self.young_modulus, self.poisson_ratio, self.radius_m, self.link_length_m)


@dataclass(frozen=True)
class RobotNames:
    """Names of the robot's elements in the compiled model (dm_control-style named access)."""

    carriage: str = "carriage"
    insertion_joint: str = "insertion"
    insertion_actuator: str = "act_M"
    tip_site: str = "tip"
    links: tuple[str, ...] = ()
    link_geoms: tuple[str, ...] = ()
    bending_joints: tuple[str, ...] = ()
    tendons: tuple[str, ...] = ()
    cable_actuators: tuple[str, ...] = ()


def add_robot(
    spec: mujoco.MjSpec, cfg: RobotConfig, base_pos_m: np.ndarray, base_quat: np.ndarray | None = None
) -> RobotNames:
    """Add the endoscope to ``spec`` with its carriage at ``base_pos_m``; return its element names."""
    quat = np.array([1.0, 0.0, 0.0, 0.0]) if base_quat is None else np.asarray(base_quat, float)
    carriage = spec.worldbody.add_body(name="carriage", pos=np.asarray(base_pos_m, float), quat=quat)
    carriage.add_joint(
        name="insertion",
        type=mujoco.mjtJoint.mjJNT_SLIDE,
        axis=[1.0, 0.0, 0.0],
        range=[-1e-3, cfg.insertion_max_mm * 1e-3 + 1e-3],
        limited=mujoco.mjtLimited.mjLIMITED_TRUE,
        damping=[cfg.insertion_damping, 0.0, 0.0],
        armature=0.05,
    )
    # The carriage itself is a massive, non-colliding block (the drive unit outside the patient).
    carriage.add_geom(
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[0.004, 0.008, 0.008],
        pos=[-0.004, 0.0, 0.0],
        mass=0.05,
        contype=0,
        conaffinity=0,
        rgba=[0.3, 0.3, 0.35, 1.0],
    )

    ll = cfg.link_length_m
    r = cfg.radius_m
    # Explicit mass: a capsule's end caps would otherwise inflate it.
    link_mass = cfg.density * math.pi * r**2 * ll
    k_bend = cfg.bending_k
    k_tors = cfg.torsion_k
    first_bending = cfg.n_links - cfg.n_bending_links
    links, geoms, joints = [], [], []
    parent = carriage
    for i in range(cfg.n_links):
        body = parent.add_body(name=f"link_{i}", pos=[0.0 if i == 0 else ll, 0.0, 0.0])
        if i > 0:
            for axis_name, axis, k in (("y", [0, 1, 0], k_bend), ("z", [0, 0, 1], k_bend)):
                name = f"bend{axis_name}_{i}"
                body.add_joint(
                    name=name,
                    type=mujoco.mjtJoint.mjJNT_HINGE,
                    axis=axis,
                    stiffness=[k, 0.0, 0.0],
                    damping=[cfg.viscous_time_s * k, 0.0, 0.0],
                )
                joints.append(name)
            if cfg.model_torsion:
                body.add_joint(
                    name=f"twist_{i}",
                    type=mujoco.mjtJoint.mjJNT_HINGE,
                    axis=[1, 0, 0],
                    stiffness=[k_tors, 0.0, 0.0],
                    damping=[cfg.viscous_time_s * k_tors, 0.0, 0.0],
                )
        bending = i >= first_bending
        geom_name = f"link_geom_{i}"
        body.add_geom(
            name=geom_name,
            type=mujoco.mjtGeom.mjGEOM_CAPSULE,
            fromto=[0.0, 0.0, 0.0, ll, 0.0, 0.0],
            size=[r, 0.0, 0.0],
            mass=link_mass,
            friction=[cfg.friction, 0.005, 0.0001],
            contype=ROBOT_CONTYPE,
            conaffinity=ROBOT_CONAFFINITY,
            rgba=[0.95, 0.55, 0.15, 1.0] if bending else [0.25, 0.45, 0.85, 1.0],
        )
        links.append(body.name)
        geoms.append(geom_name)
        # Cable routing sites: the anchor link (last passive) and every bending link, at the link's end.
        if i >= first_bending - 1:
            for c, ang in enumerate(CABLE_ANGLES):
                off = cfg.tendon_offset_mm * 1e-3
                body.add_site(
                    name=f"cable{c + 1}_s{i}",
                    pos=[ll, off * math.cos(ang), off * math.sin(ang)],
                    size=[0.0006, 0.0, 0.0],
                    rgba=[0.1, 0.1, 0.1, 1.0],
                )
        if i == cfg.n_links - 1:
            body.add_site(name="tip", pos=[ll + r, 0.0, 0.0], size=[0.0015, 0.0, 0.0], rgba=[1, 0, 0, 1])
        parent = body

    tendons, actuators = [], []
    for c in range(4):
        t = spec.add_tendon(name=f"tendon_{CABLE_NAMES[c]}", width=0.0005, rgba=[0.1, 0.1, 0.1, 1.0])
        for i in range(first_bending - 1, cfg.n_links):
            t.wrap_site(f"cable{c + 1}_s{i}")
        tendons.append(t.name)
        act = spec.add_actuator(
            name=f"act_{CABLE_NAMES[c]}",
            target=t.name,
            trntype=mujoco.mjtTrn.mjTRN_TENDON,
        )
        act.set_to_position(kp=cfg.cable_kp)
        # Pull-only: a negative force shortens the tendon.
        act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.forcerange = [-cfg.cable_max_force, 0.0]
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_FALSE
        actuators.append(act.name)
    ins = spec.add_actuator(name="act_M", target="insertion", trntype=mujoco.mjtTrn.mjTRN_JOINT)
    ins.set_to_position(kp=cfg.insertion_kp)
    ins.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
    ins.forcerange = [-cfg.insertion_max_force, cfg.insertion_max_force]
    ins.ctrllimited = mujoco.mjtLimited.mjLIMITED_FALSE
    return RobotNames(
        links=tuple(links),
        link_geoms=tuple(geoms),
        bending_joints=tuple(joints),
        tendons=tuple(tendons),
        cable_actuators=tuple(actuators),
    )


def cable_targets(rest_lengths_m: np.ndarray, pulls_mm: np.ndarray, slack_mm: float) -> np.ndarray:
    """Tendon-length set-points for the four pull-only cable servos.

    Cables are driven as antagonistic pairs (as in the authors' SOFA scene): the net pull of a pair
    ``u_i = pull_i - pull_antagonist`` shortens cable ``i`` by ``u_i`` and pays out its antagonist by the
    same amount plus up to ``slack_mm`` of slack, so the released cable never fights the pulled one
    (two length-controlled antagonists would lock the joint).
    """
    pulls = np.asarray(pulls_mm, float)  # (4,) or (n, 4): one row per substep
    net = pulls - pulls[..., list(ANTAGONIST)]
    slack = np.clip(-net, 0.0, slack_mm)
    return rest_lengths_m - (net - slack) * 1e-3
