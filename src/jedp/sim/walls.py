"""Compliant lumen walls: rings of capsule patches, each on a radial spring-damper slide joint.

A patch is a short capsule lying on the lumen surface along the local centreline tangent. Its slide joint
points inward (towards the centreline); a spring of stiffness ``k`` holds it at the rest surface and a
critically damped damper removes ringing. Pushing on a patch moves it outward by ``F / k`` - the wall is
compliant - and a generalized force ``k * d(t)`` on the joint makes the wall move to ``d(t)`` (peristalsis,
pulsation) while staying just as compliant around that moving rest position.

Wall stiffness is derived from the tissue: a patch of area ``A`` on a wall layer of thickness ``h`` and
Young's modulus ``E_t`` is an axial spring ``k = E_t A / h``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property

import mujoco
import numpy as np

from jedp.sim.robot import ROBOT_CONAFFINITY, ROBOT_CONTYPE

WALL_CONTYPE = ROBOT_CONAFFINITY
WALL_CONAFFINITY = ROBOT_CONTYPE


@dataclass(frozen=True)
class TissueConfig:
    """Mechanics of the wall tissue."""

    young_modulus: float = 3000.0
    """Tissue Young's modulus in Pa (the authors' SOFA stomach uses 3000)."""
    thickness_mm: float = 3.0
    """Thickness of the compliant wall layer behind each patch."""
    patch_mass_g: float = 2.0
    """Moving mass of one patch."""
    damping_ratio: float = 1.0
    """Damping ratio of each patch's spring-damper (1 = critical)."""
    travel_mm: float = 15.0
    """Largest radial travel of a patch inward (joint limit), and outward unless ``outward_travel_mm`` is set."""
    outward_travel_mm: float | None = None
    """Largest outward travel (joint limit): the organs around the stomach stop a wall pushed out. A
    limit below ~5 mm also keeps the gaps between neighbouring patches narrower than the robot. None:
    ``travel_mm`` (v0)."""
    patch_radius_mm: float = 4.0
    """Radius of the capsule patches."""
    friction: float = 0.1
    """Wall friction coefficient (the SOFA scene uses 0.1)."""

    def __post_init__(self) -> None:
        for name in ("young_modulus", "thickness_mm", "patch_mass_g", "travel_mm", "patch_radius_mm"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"TissueConfig.{name} must be a positive finite number, got {value!r}")
        if self.outward_travel_mm is not None and not (
            math.isfinite(self.outward_travel_mm) and self.outward_travel_mm > 0
        ):
            raise ValueError(
                f"TissueConfig.outward_travel_mm must be positive and finite, got {self.outward_travel_mm!r}"
            )
        if self.damping_ratio < 0:
            raise ValueError(f"TissueConfig.damping_ratio must be >= 0, got {self.damping_ratio!r}")


@dataclass
class PatchSet:
    """What the anatomy needs to know about its wall patches after building them."""

    joint_names: list[str] = field(default_factory=list)
    geom_names: list[str] = field(default_factory=list)
    """The patches' capsule geoms, in the order of ``joint_names``."""
    arc_mm: list[float] = field(default_factory=list)
    """Arc length of each patch along its centreline (for travelling waves)."""
    angle: list[float] = field(default_factory=list)
    """Angle of each patch around the centreline (0 = outer side / greater curvature)."""
    group: list[int] = field(default_factory=list)
    """Which tube the patch belongs to (anatomy-specific)."""
    stiffness: list[float] = field(default_factory=list)

    def arrays(self) -> dict[str, np.ndarray]:
        return {
            "arc_mm": np.asarray(self.arc_mm),
            "angle": np.asarray(self.angle),
            "group": np.asarray(self.group, dtype=int),
            "stiffness": np.asarray(self.stiffness),
        }


def add_ring_patches(
    spec: mujoco.MjSpec,
    patches: PatchSet,
    tissue: TissueConfig,
    *,
    prefix: str,
    center_m: np.ndarray,
    tangent: np.ndarray,
    outward: np.ndarray,
    radius_fn,
    n_around: int,
    arc_mm: float,
    spacing_mm: float,
    group: int = 0,
    rgba: tuple[float, float, float, float] = (0.85, 0.45, 0.5, 0.55),
) -> None:
    """Add one ring of ``n_around`` patches around ``center_m``.

    ``outward`` is the unit normal (perpendicular to ``tangent``) that defines angle 0; ``radius_fn(angle)``
    gives the lumen radius in mm at that angle.
    """
    t = tangent / np.linalg.norm(tangent)
    n0 = outward - np.dot(outward, t) * t
    n0 /= np.linalg.norm(n0)
    b0 = np.cross(t, n0)
    half_len_m = 0.5 * spacing_mm * 1e-3
    pr_m = tissue.patch_radius_mm * 1e-3
    mass = tissue.patch_mass_g * 1e-3
    for j in range(n_around):
        ang = 2.0 * math.pi * j / n_around
        radial = math.cos(ang) * n0 + math.sin(ang) * b0
        r_mm = float(radius_fn(ang))
        # The capsule's inner surface sits at the lumen radius.
        pos = center_m + radial * (r_mm * 1e-3 + pr_m)
        area_m2 = (2.0 * math.pi * r_mm / n_around) * spacing_mm * 1e-6
        k = tissue.young_modulus * area_m2 / (tissue.thickness_mm * 1e-3)
        c = 2.0 * tissue.damping_ratio * math.sqrt(k * mass)
        name = f"{prefix}_{j}"
        body = spec.worldbody.add_body(name=name, pos=pos)
        body.add_joint(
            name=f"{name}_slide",
            type=mujoco.mjtJoint.mjJNT_SLIDE,
            axis=-radial,
            stiffness=[k, 0.0, 0.0],
            damping=[c, 0.0, 0.0],
            range=[-(tissue.outward_travel_mm or tissue.travel_mm) * 1e-3, tissue.travel_mm * 1e-3],
            limited=mujoco.mjtLimited.mjLIMITED_TRUE,
        )
        body.add_geom(
            name=f"{name}_geom",
            type=mujoco.mjtGeom.mjGEOM_CAPSULE,
            fromto=np.concatenate([-t * half_len_m, t * half_len_m]),
            size=[pr_m, 0.0, 0.0],
            mass=mass,
            friction=[tissue.friction, 0.005, 0.0001],
            contype=WALL_CONTYPE,
            conaffinity=WALL_CONAFFINITY,
            rgba=list(rgba),
        )
        patches.joint_names.append(f"{name}_slide")
        patches.geom_names.append(f"{name}_geom")
        patches.arc_mm.append(arc_mm)
        patches.angle.append(ang)
        patches.group.append(group)
        patches.stiffness.append(k)


def add_guide_tube(
    spec: mujoco.MjSpec,
    *,
    name: str,
    start_m: np.ndarray,
    end_m: np.ndarray,
    inner_radius_mm: float,
    n_around: int = 6,
    rod_radius_mm: float = 2.0,
    frictionless: bool = False,
) -> None:
    """A rigid guide (esophagus overtube, vascular sheath) of static rods around the robot's entry path.

    ``frictionless``: the rods' contacts have no friction rows (``condim`` 1, taking precedence over the
    links' 3 through ``priority``), as in a lubricated overtube. Where the passive shaft lies in the guide
    over most of its length, most contacts are rod contacts, and without their friction rows (two each
    under an elliptic cone, four under a pyramidal one) the constraint solve is much cheaper
    (``benchmarks/substep_profile.py``). Otherwise a rod contact mixes to the link's friction (0.1; MuJoCo
    takes the larger coefficient).
    """
    axis = np.asarray(end_m, float) - np.asarray(start_m, float)
    axis /= np.linalg.norm(axis)
    helper = np.array([0.0, 0.0, 1.0]) if abs(axis[2]) < 0.9 else np.array([0.0, 1.0, 0.0])
    n0 = np.cross(axis, helper)
    n0 /= np.linalg.norm(n0)
    b0 = np.cross(axis, n0)
    off = (inner_radius_mm + rod_radius_mm) * 1e-3
    for j in range(n_around):
        ang = 2.0 * math.pi * j / n_around
        d = off * (math.cos(ang) * n0 + math.sin(ang) * b0)
        spec.worldbody.add_geom(
            name=f"{name}_{j}",
            type=mujoco.mjtGeom.mjGEOM_CAPSULE,
            fromto=np.concatenate([start_m + d, end_m + d]),
            size=[rod_radius_mm * 1e-3, 0.0, 0.0],
            contype=WALL_CONTYPE,
            conaffinity=WALL_CONAFFINITY,
            friction=[0.05, 0.005, 0.0001],
            condim=1 if frictionless else 3,
            priority=1 if frictionless else 0,
            rgba=[0.6, 0.6, 0.65, 0.35],
        )


def pair_patches_with_robot(spec: mujoco.MjSpec, patch_geoms: Sequence[str], robot_geoms: Sequence[str]) -> int:
    """Detect robot-patch contacts through explicit geom pairs instead of MuJoCo's broadphase; return their number.

    The broadphase sweeps every patch body against every other (neighbouring patches' boxes overlap) only to
    reject those pairs by ``contype``: on Stomach-v1 in contact that was a quarter of a substep. With the
    patches out of the broadphase (``contype = conaffinity = 0``) and one explicit pair per (patch, link)
    that the bitmasks let collide, carrying the parameters MuJoCo would have mixed for the two geoms, the
    contacts are the same and come in the same order (pairs are merged by body signature), so the simulation
    is bit for bit the one without pairs (``tests/test_wall_pairs.py``). ``_mixed_contact`` says when the
    mixing is exact; it raises otherwise, as this does when anything but the robot could touch a patch.

    The pairs' parameters are fixed when the model is compiled: editing ``model.geom_friction`` (or solref,
    priority, ...) afterwards no longer changes robot-wall contacts, ``model.pair_*`` does.
    """
    geoms = {g.name: g for g in spec.geoms if g.name}
    patches = [geoms[n] for n in patch_geoms]
    links = [geoms[n] for n in robot_geoms]
    if not patches or not links:
        return 0
    if spec.excludes:
        raise ValueError("explicit wall pairs ignore <exclude>: build with SimConfig(wall_pairs=False)")
    # Patches share a few bitmasks: test every other geom against each mask once, not against each patch.
    masks = {(p.contype, p.conaffinity) for p in patches}
    robot = set(robot_geoms)
    for g in spec.geoms:
        if g.name not in robot and any(_collide((g.contype, g.conaffinity), m) for m in masks):
            raise ValueError(
                f"geom {g.name or '(unnamed)'} collides with the wall patches, which only the robot may touch "
                "through explicit pairs: build with SimConfig(wall_pairs=False)"
            )
    # Read each geom's parameters once and mix each distinct (patch, link) combination once.
    patch_params = [_ContactParams.of(g) for g in patches]
    link_params = [_ContactParams.of(g) for g in links]
    mixed: dict[tuple, dict] = {}
    pairs = []
    for lp in link_params:
        for pp in patch_params:
            if _collide(pp.mask, lp.mask):
                key = (pp.key, lp.key)
                if key not in mixed:
                    mixed[key] = _mixed_contact(pp, lp)
                pairs.append((pp.name, lp.name, mixed[key]))
    for patch in patches:
        patch.contype, patch.conaffinity = 0, 0
    for patch, link, params in pairs:
        spec.add_pair(geomname1=patch, geomname2=link, **params)
    return len(pairs)


def _collide(mask_a: tuple[int, int], mask_b: tuple[int, int]) -> bool:
    """MuJoCo's bitmask test on (contype, conaffinity): may the broadphase pair two such geoms?"""
    return bool((mask_a[0] & mask_b[1]) or (mask_b[0] & mask_a[1]))


@dataclass(frozen=True)
class _ContactParams:
    """What MuJoCo mixes for a contact, read once from an ``MjsGeom``."""

    name: str
    mask: tuple[int, int]
    priority: int
    condim: int
    friction: tuple[float, ...]
    solref: tuple[float, ...]
    solimp: tuple[float, ...]
    margin: float
    gap: float
    adhesion: float

    @classmethod
    def of(cls, g: mujoco.MjsGeom) -> _ContactParams:
        return cls(
            g.name,
            (g.contype, g.conaffinity),
            g.priority,
            g.condim,
            tuple(g.friction),
            tuple(g.solref),
            tuple(g.solimp),
            g.margin,
            g.gap,
            g.adhesion,
        )

    @cached_property
    def key(self) -> tuple:
        """Everything but the name: geoms with equal keys mix alike."""
        return (
            self.priority,
            self.condim,
            self.friction,
            self.solref,
            self.solimp,
            self.margin,
            self.gap,
            self.adhesion,
        )


def _mixed_contact(a: _ContactParams, b: _ContactParams) -> dict:
    """The contact parameters MuJoCo derives for geoms ``a`` and ``b``, as ``MjSpec.add_pair`` arguments.

    A higher priority decides condim, friction, solref and solimp; equal priorities take the larger condim
    and friction (``option.fricmix = max``, MuJoCo's default) and mix solref/solimp (4.0 weighted them by a
    per-geom ``solmix``, which 4.1 removed for the global ``option.solmix``): the mix is reproduced exactly,
    on every version, only when both sides agree.
    MuJoCo 4.0 adds the two margins and the two gaps (3.x took the larger), so each may be non-zero on one
    side at most, where both rules agree; adhesion must be zero. ValueError otherwise.
    """
    for name in ("margin", "gap"):
        if getattr(a, name) and getattr(b, name):
            raise ValueError(f"{a.name!r} and {b.name!r} both have a {name}: MuJoCo versions mix it differently")
    if a.adhesion or b.adhesion:
        raise ValueError(f"{a.name!r} or {b.name!r} has adhesion, which explicit wall pairs do not carry")
    if a.priority != b.priority:
        w = a if a.priority > b.priority else b
        condim, friction, solref, solimp = w.condim, w.friction, list(w.solref), list(w.solimp)
    else:
        if (a.solref, a.solimp) != (b.solref, b.solimp):
            raise ValueError(f"{a.name!r} and {b.name!r} differ in solref/solimp: MuJoCo would mix them")
        condim, friction = max(a.condim, b.condim), tuple(np.maximum(a.friction, b.friction))
        solref, solimp = list(a.solref), list(a.solimp)
    slide, spin, roll = friction
    return {
        "condim": condim,
        "friction": [slide, slide, spin, roll, roll],
        "solref": solref,
        "solimp": solimp,
        "margin": a.margin + b.margin,
        "gap": a.gap + b.gap,
    }
