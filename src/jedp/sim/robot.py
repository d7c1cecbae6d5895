"""The tendon-driven deformable endoscope, built in code with ``mujoco.MjSpec``.

Layout (robot frame: x = entry axis, the robot points along +x when straight)::

    carriage --slide M-- link_0 -- link_1 -- ... -- link_{N-1} [tip]
                         |<----- passive (>= 85 %) ----->|<- bending ->|

* Each link is a capsule of radius ``radius_mm``. Consecutive links are joined by two orthogonal bending
  hinges (about y and z) whose stiffness follows beam theory (``k = E I / l``, see ``materials``), and,
  when ``model_torsion`` is on, a torsion hinge about x (``k = G J / l``).
* Damping, chosen by ``RobotConfig.damping_model`` (see "Damping models" below). The default,
  ``"kelvin_voigt"``, is v0's viscous joint damping ``c = viscous_time_s * k`` alone.
* Four cables C1..C4 run at ``tendon_offset_mm`` from the backbone at 0°, 90°, 180°, 270° around x
  (C1 on +y, C2 on +z, C3 on -y, C4 on -z), through one site per link of the bending section, anchored
  on the last passive link. Each cable is a pull-only position servo on its tendon length.
* The insertion M is a slide joint of the carriage along x, driven by a position servo.

Damping models
--------------
Small bending vibrations of the clamped chain obey ``M theta'' + C theta' + K theta = 0`` in the hinge angles of
one bending plane, with ``K = k I`` and ``M`` the chain's mass matrix at the straight pose
(``materials.chain_mass_matrix``). Its modes ``phi_n`` (mass-normalised: ``phi_mᵀ M phi_n = delta_mn``,
``K phi_n = omega_n² M phi_n``) get the damping ratio ``zeta_n = phi_nᵀ C phi_n / (2 omega_n)``.

* ``"kelvin_voigt"`` (default, v0 bit for bit): ``C = tau K`` with ``tau = viscous_time_s``, so
  ``zeta_n = tau omega_n / 2`` grows with frequency. The first mode (omega_1 = 1.24 / 1.52 / 1.96 rad/s, a period
  of 5.1 / 4.1 / 3.2 s at E = 10 / 15 / 25 kPa) gets only zeta_1 = 0.012-0.020, and the shaft swings for tens of
  seconds after a cable command.
* ``"modal"``: the same joint damping plus modal damping terms that lift each slow mode to ``zeta =
  modal_damping_ratio``::

      C = tau K + sum_{n : tau omega_n / 2 < zeta} d_n (M phi_n)(M phi_n)ᵀ,    d_n = 2 zeta omega_n - tau omega_n²

  so that ``phi_nᵀ C phi_n = 2 omega_n max(zeta, tau omega_n / 2)`` and the modes stay uncoupled: ``zeta_n =
  max(zeta, tau omega_n / 2)``. This is a mode-independent floor (the loss factor ``eta = 2 zeta`` that a
  hysteretic material shows at resonance) where Kelvin-Voigt damping alone is too weak (the first mode; the
  second too when ``zeta > tau omega_2 / 2``, i.e. 0.077 at 10 kPa), and v0's damping for the faster modes.
  Each term is a MuJoCo fixed tendon per bending plane, of length ``sum_i (M phi_n)_i theta_i`` and damping
  ``d_n`` (0.09-0.12 s⁻¹ for the first mode at 10-25 kPa): the physics stays one ``mujoco.rollout`` call per
  control period, and the 2 tendons of the defaults add about 4 µs to a 55 µs ``mj_step`` (+5 % per RL step).
  ``M`` and ``phi_n`` come from the bare chain at the straight pose (cables and contacts left out); when the
  robot bends far or touches a wall the extra term still only dissipates (it is positive semi-definite), but
  it is no longer exactly modal. Only bending is lifted: torsion (``model_torsion``) keeps Kelvin-Voigt alone.

  Rejected: (a) mass-proportional (Rayleigh) damping ``alpha M`` needs drag on the links' absolute velocities.
  MuJoCo's fluid model (``opt.viscosity``, an option of the whole model) acts on every body, wall patches and
  carriage included, and made a free ``mj_step`` 2.9x dearer (154 against 54 µs); velocity actuators on link
  sites restrict it to the robot but add 38 actuators and 44 % (78 µs). (The same fixed tendons could carry
  ``alpha M`` exactly, as ``d_n = alpha`` on all 19 modes per plane; only the first mode needs it.)
  (b) Kelvin-Voigt damping alone with ``tau = 2 zeta / omega_1`` gives the same zeta_1, but it multiplies the
  damping of every other mode by 3-4 (zeta_2 ~ 0.3, zeta_3 ~ 0.85, modes >= 4 overdamped) and cuts the tip's
  motion 20 ms after a cable step (what a Jacobian probe measures) by 15-20 %; the modal floor leaves it as in
  v0 (``benchmarks/results/ring_down.md``).

  The loss factor is assumed, not sourced: no stored reference gives one for soft silicones (Ecoflex, Dragon
  Skin); eta ~ 0.05-0.2 at 0.1-10 Hz is the range often quoted, and the default ``zeta = 0.05`` (eta = 0.1)
  sits in it. For comparison, the rayleighMass of 0.1 s⁻¹ in public SOFA soft-robot scenes would give
  alpha / (2 omega_1) = 0.026-0.040 here.

Measured ring-downs (``benchmarks/ring_down.py``) sit about ``omega_1 h / 2`` = 0.003-0.005 above these design
values: the numerical damping of the ``discrete`` integrator at ``h = 5 ms``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Literal, get_args

import mujoco
import numpy as np

from jedp.sim import materials

#: Angular position of each cable around the backbone (radians about +x, from +y towards +z).
CABLE_ANGLES = (0.0, 0.5 * math.pi, math.pi, 1.5 * math.pi)
CABLE_NAMES = ("C1", "C2", "C3", "C4")
#: Index of the antagonist of each cable (C1<->C3, C2<->C4).
ANTAGONIST = (2, 3, 0, 1)
_ANTAGONIST_INDEX = np.array(ANTAGONIST)  # a fancy index built once, not per call

ROBOT_CONTYPE = 1
ROBOT_CONAFFINITY = 2

DampingModel = Literal["kelvin_voigt", "modal"]
#: Assumed damping ratio of soft silicone (loss factor eta = 2 zeta = 0.1; no stored source gives one).
SILICONE_DAMPING_RATIO = 0.05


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
    """Kelvin-Voigt relaxation time tau (s): joint damping = viscous_time_s * stiffness, under both damping models
    (mode n then gets zeta_n = tau omega_n / 2 from it)."""
    damping_model: DampingModel = "kelvin_voigt"
    """How the backbone is damped (module docstring, "Damping models"). ``"kelvin_voigt"`` (default, v0 exactly):
    joint damping ``viscous_time_s * k`` only, zeta_1 = 0.012-0.020. ``"modal"``: plus fixed-tendon modal damping
    ``d_n = 2 zeta omega_n - tau omega_n²`` on each bending mode with ``tau omega_n / 2 < zeta``, giving
    ``zeta_n = max(modal_damping_ratio, tau omega_n / 2)``."""
    modal_damping_ratio: float = SILICONE_DAMPING_RATIO
    """Damping-ratio floor zeta of every bending mode under ``damping_model="modal"`` (ignored otherwise); the
    default 0.05 is an assumed loss factor eta = 2 zeta = 0.1 for soft silicone."""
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
            (
                "damping_model",
                f"be one of {get_args(DampingModel)}",
                self.damping_model in get_args(DampingModel),
            ),
            (
                "modal_damping_ratio",
                "lie in (0, 1)",
                fin(self.modal_damping_ratio) and 0.0 < self.modal_damping_ratio < 1.0,
            ),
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

    @property
    def link_mass_kg(self) -> float:
        """Mass of one link: a solid cylinder of the link's length (the capsule's end caps would inflate it)."""
        return self.density * math.pi * self.radius_m**2 * self.link_length_m

    def bending_modes(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Bending modes of the straight chain clamped at the carriage, in one plane (both planes are alike).

        Returns ``(omega, phi, M)``: natural angular frequencies (rad/s, ascending), mass-normalised mode shapes
        in the hinge angles (columns) and the chain's mass matrix (``materials.chain_mass_matrix``).
        """
        m = self.link_mass_kg
        inertia = materials.capsule_transverse_inertia(m, self.radius_m, self.link_length_m)
        mass = materials.chain_mass_matrix(self.n_links, self.link_length_m, m, inertia)
        omega, phi = materials.chain_bending_modes(mass, self.bending_k)
        return omega, phi, mass

    def modal_damping_rates(self) -> np.ndarray:
        """Modal damping ``d_n`` (1/s) added to each bending mode: ``2 zeta omega_n - tau omega_n²`` where positive
        under ``damping_model="modal"``, else 0 (always 0 under ``"kelvin_voigt"``)."""
        if self.damping_model != "modal":
            return np.zeros(self.n_links - 1)
        omega, _, _ = self.bending_modes()
        return np.maximum(2.0 * self.modal_damping_ratio * omega - self.viscous_time_s * omega**2, 0.0)

    def bending_damping_ratios(self) -> np.ndarray:
        """Design damping ratio of each bending mode, ``(d_n + tau omega_n²) / (2 omega_n)`` (ascending modes)."""
        omega, _, _ = self.bending_modes()
        return (self.modal_damping_rates() + self.viscous_time_s * omega**2) / (2.0 * omega)

    def with_target_damping(self, zeta: float = SILICONE_DAMPING_RATIO) -> RobotConfig:
        """This config with the modal damping floor: every bending mode damped at least ``zeta`` (first mode: exactly).

        The modes are computed from the config's own stiffness when the robot is built, so a later
        ``replace(cfg, young_modulus=...)`` keeps the floor at ``zeta``.
        """
        return replace(self, damping_model="modal", modal_damping_ratio=zeta)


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
    damping_tendons: tuple[str, ...] = ()
    """Fixed tendons that carry the modal damping (empty under ``damping_model="kelvin_voigt"``)."""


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
    link_mass = cfg.link_mass_kg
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
        damping_tendons=_add_modal_damping(spec, cfg),
    )


def _add_modal_damping(spec: mujoco.MjSpec, cfg: RobotConfig) -> tuple[str, ...]:
    """Fixed tendons ``L_n = (M phi_n)ᵀ theta`` with damping ``d_n``: a damping force ``-d_n (M phi_n)(M phi_n)ᵀ
    theta'`` on the hinges of each bending plane (module docstring). None under ``"kelvin_voigt"``."""
    rates = cfg.modal_damping_rates()
    if not rates.any():
        return ()
    _, phi, mass = cfg.bending_modes()
    names = []
    # Added after the cables, so the cable tendons keep their ids.
    for n in np.flatnonzero(rates):
        coef = mass @ phi[:, n]
        for axis in ("y", "z"):
            t = spec.add_tendon(name=f"damp_mode{n + 1}_{axis}")
            for i in range(1, cfg.n_links):
                t.wrap_joint(f"bend{axis}_{i}", float(coef[i - 1]))
            t.damping = [float(rates[n]), 0.0, 0.0]
            names.append(t.name)
    return tuple(names)


def cable_targets(rest_lengths_m: np.ndarray, pulls_mm: np.ndarray, slack_mm: float) -> np.ndarray:
    """Tendon-length set-points for the four pull-only cable servos.

    Cables are driven as antagonistic pairs (as in the authors' SOFA scene): the net pull of a pair
    ``u_i = pull_i - pull_antagonist`` shortens cable ``i`` by ``u_i`` and pays out its antagonist by the
    same amount plus up to ``slack_mm`` of slack, so the released cable never fights the pulled one
    (two length-controlled antagonists would lock the joint).
    """
    pulls = np.asarray(pulls_mm, float)  # (4,) or (n, 4): one row per substep
    net = pulls - pulls[..., _ANTAGONIST_INDEX]
    slack = np.minimum(np.maximum(-net, 0.0), slack_mm)
    return rest_lengths_m - (net - slack) * 1e-3


def random_bend_pulls(rng: np.random.Generator, low_mm: float, high_mm: float) -> np.ndarray:
    """Cable pulls (C1..C4, mm) bending in a random direction: the pull split between two neighbouring cables."""
    pulls = np.zeros(4)
    ang = rng.uniform(0, 2 * np.pi)
    mag = rng.uniform(low_mm, high_mm)
    k = int(ang // (np.pi / 2)) % 4
    frac = (ang % (np.pi / 2)) / (np.pi / 2)
    pulls[k] = mag * (1 - frac)
    pulls[(k + 1) % 4] = mag * frac
    return pulls
