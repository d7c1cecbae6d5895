"""The vessel of ``JEDP/Vessel-v2``: v1's aortic bifurcation on the paper's clock, started in the parent vessel,
with targets at the closed ends of both branches.

The anatomy is v1's (``jedp.anatomies.vessel_v1``: the same sourced, x 2 scaled geometry, 60 deg lordotic
bend, compliant pulsating wall and pulsatile flow drag, every number with its source there). What changes:

**Time** is Stomach-v2's (``jedp.anatomies.stomach_v2``, where the reading of the paper's 40 Hz scene and 4 Hz
training rate is written out): 250 ms decisions for every method (``env.unwrapped.dt == 0.25``), JEDP-RL's
five probes and the return move of 25 ms each inside the decision, and the action gains v1's x 250 / 60, so the
drive's (33.3 mm/s) and the cables' (6.7 mm/s) top speeds stay v1's. In the vessel the flow pushes on every
link, so JEDP-RL's probes run with collisions on (``JacobianObservationWrapper(probe_contacts="auto")``): a
collision-free probe would let the flow sweep the shaft through the wall.

**Start in the parent vessel.** The paper's vessel "starts the robot in the parent vessel". An episode starts
with the tip in the aorta (``START_VESSEL_V2``: 40-50 mm of drive travel, the tip 45-54 mm along the aorta's
60 mm axis, in its funnel before the iliacs part; a bend pull of 0-1.5 mm in a random direction; 0.5 s at rest
under the pulsation), reached by a scripted insertion that is not navigation and is stored once per process
(``jedp.sim.start_states``). Until 2026-12-25 the starts lay at 20-45 mm: the shaft behind the bending section was
then still in the sheath or the straight aorta for an episode's first steps (a passive link on the wall in 1 % of
steps 1-4, 33 % of steps 5-9, ~80 % from step 15 on), a fifth of each episode spent inserting before the vessel
acts on the shaft at all.

**Targets at the ends of the two branches** ("targets ... at the ends of two branches"): each iliac's green
zone is a sphere of radius 25 mm on its centreline 20 mm before its end (``end_zone_mm``), so the targets lie on
the wall of its last ~43 mm (30 % of its length), 5 per branch in each list, reached by a scripted
steer-and-insert from a start.

**Closed ends.** v1's iliacs are open, and past ~160 mm of insertion the robot could leave the model through
them. v2 closes each iliac with a rigid end cap (a disk across the lumen and the patches around it,
``end_cap_thickness_mm``), part of the anatomy's wall. The cap is where the model ends, not an anatomical
occlusion: the modelled flow still runs through it (the external iliac goes on in the body). With the ends
closed an episode cannot leave the vessel, so none ends as "left the vessel"; the calibration counts tips that
end an episode outside the lumen anyway (``benchmarks/results/vessel_v2_calibration.md``).

**Measured** (``python benchmarks/vessel_v2_calibration.py``: the ``jacobian`` controller, 200 episodes over both
lists, 2026-12-25): **SR 100 % in each iliac** within the 72-decision limit, NS median 23 (p90 35, so twice it is
70), navigation time 5.75 s, no unstable episode and no tip outside the lumen, and a passive link on the vessel's
wall at the end of **52 %** of its steps (Vessel-v1: 40 %): the v2 issue's three checks. The controller steers
along the lumen (``route_mm``, ``backtrack_mm``: the aorta's and the target iliac's centrelines, and the parting
point while the tip is past the carina in the other iliac). Aimed straight at the target (before 2026-12-25, from
the 20-45 mm starts) it reached 83 % upper but 55 % lower: a straight line to a target in the other iliac is a
local minimum (in the wrong iliac, going deeper first brings the tip closer), so it entered the wrong branch and
never backed out; its 77 % of steps on the wall counted those episodes wedged in the wrong iliac for 160
decisions (52 % over its successes' steps). On the route from the 20-45 mm starts: 100 / 99 %, but 49.2 % of steps
on the wall, the shallow starts' first steps having no shaft out to lean on. The non-oracle ``jacobian-physical``
(physical probes inside the decision, collisions on) on the route: lower 89 %, upper 98 % within the limit (100 %
within 160), NS median 39, 39 % of its steps with a passive link on the wall (``vessel_v2_calibration_physical.md``).
What was tried before the route (start depths and bends, clocks, error caps) is in ``docs/anatomies.md``.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from jedp.anatomies.registry import AnatomyEntry, knob_factory, random_bend_pulls, register_anatomy
from jedp.anatomies.stomach_v2 import DECISION_S, ENV_KWARGS_V2
from jedp.anatomies.vessel_v1 import BRANCHES, ROBOT_VESSEL_V1, VesselV1, VesselV1Config
from jedp.sim.anatomy import GreenZone
from jedp.sim.physics import SimConfig
from jedp.sim.start_states import StartStates
from jedp.sim.walls import WALL_CONAFFINITY, WALL_CONTYPE


@dataclass(frozen=True)
class VesselV2Config(VesselV1Config):
    """v1's vessel (``VesselV1Config``) with closed iliac ends and target zones at them."""

    end_cap_thickness_mm: float = 2.0
    """Thickness of the rigid disk closing each iliac's end (its radius reaches behind the wall patches)."""
    end_zone_mm: float = 20.0
    """The green zone's centre lies on each iliac's centreline this far before its end."""
    end_zone_radius_mm: float = 25.0
    """Radius of each branch-end green zone (mm): with the iliac's 9.7 mm lumen radius, its wall is in the zone
    over the last ~43 mm (30 % of the iliac)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        for name in ("end_cap_thickness_mm", "end_zone_radius_mm"):
            if not getattr(self, name) > 0:
                raise ValueError(f"VesselV2Config.{name} must be > 0, got {getattr(self, name)!r}")
        if not 0 <= self.end_zone_mm <= self.branch_length_mm:
            raise ValueError(
                f"VesselV2Config.end_zone_mm must lie in [0, branch_length_mm={self.branch_length_mm}], "
                f"got {self.end_zone_mm!r}"
            )


class VesselV2(VesselV1):
    """v1's aortic bifurcation with both iliacs closed by rigid end caps and green zones at their ends."""

    name = "vessel_v2"
    rigid_wall_geoms = ("carina", *(f"end_cap_{b}" for b in BRANCHES))

    def __init__(self, cfg: VesselV2Config | None = None) -> None:
        super().__init__(cfg or VesselV2Config())

    def build(self, spec: mujoco.MjSpec) -> None:
        super().build(spec)
        c = self.cfg
        half = 0.5 * c.end_cap_thickness_mm
        for label in BRANCHES:
            # A disk across the lumen just past the iliac's end, wide enough to reach behind its last patches.
            center = self._branch_point(label, c.branch_length_mm + half)
            axis = self.to_world_dir(center, self.branch_dirs[label])
            quat = np.zeros(4)
            mujoco.mju_quatZ2Vec(quat, axis)
            geom = spec.worldbody.add_geom(
                name=f"end_cap_{label}",
                type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                pos=self.to_world_mm(center) * 1e-3,
                quat=quat,
                size=[(c.branch_radius_mm + 2.0 * c.tissue.patch_radius_mm) * 1e-3, half * 1e-3, 0.0],
                contype=WALL_CONTYPE,
                conaffinity=WALL_CONAFFINITY,
                friction=[c.tissue.friction, 0.005, 0.0001],
                rgba=[0.7, 0.2, 0.2, 0.5],
            )
            self._wall_contact(geom)

    def route_mm(self, target_mm: np.ndarray, branch: str | None) -> np.ndarray | None:
        """The aorta's centreline from the inlet to where the iliac centrelines meet, then the target's
        iliac's centreline to the target's arc along it (world points, about 2 mm apart)."""
        if branch not in self.branch_dirs:
            return None
        step = 2.0
        trunk_u = np.arange(0.0, self.branch_origin_u_mm, step)
        # The aorta's section centres run into the funnel's -y side (``trunk_section``); the iliac's axis starts
        # from its own origin, so the route joins them where the aorta's part ends.
        trunk = np.array([self.trunk_section(float(u))[0] for u in trunk_u])
        arc = float(np.clip(self.branch_arc_mm(target_mm, branch), 0.0, self.cfg.branch_length_mm))
        branch_s = np.append(np.arange(0.0, arc, step), arc)
        iliac = self.branch_origin_mm + branch_s[:, None] * self.branch_dirs[branch]
        return self.to_world_mm(np.concatenate([trunk, iliac]))

    def backtrack_mm(self, tip_mm: np.ndarray, branch: str | None) -> np.ndarray | None:
        """The iliacs' parting point (where their centrelines meet) while the tip lies in the other iliac past
        the carina's apex: from there only backing out leads to ``branch``."""
        if branch not in self.branch_dirs:
            return None
        q = self.to_design_mm(tip_mm)
        other = next(b for b in self.branch_dirs if b != branch)
        past_apex = self._branch_arc(q, other) > self.carina_apex_arc_mm
        if past_apex and self._branch_depth_mm(q, other) > self._branch_depth_mm(q, branch):
            return self.to_world_mm(self.branch_origin_mm)
        return None

    @property
    def green_zones(self) -> tuple[GreenZone, ...]:
        c = self.cfg
        return tuple(
            GreenZone(
                center_mm=tuple(float(x) for x in self.branch_centerline_mm(label, c.branch_length_mm - c.end_zone_mm)),
                radius_mm=c.end_zone_radius_mm,
                branch=label,
            )
            for label in BRANCHES
        )


make_vessel_v2 = knob_factory(VesselV2, VesselV2Config)

#: Time stepping: v1's vessel (Newton, explicit wall pairs) at 250 ms per decision.
SIM_VESSEL_V2 = SimConfig(wall_pairs=True, control_period_s=DECISION_S)
#: Where episodes start: the tip in the aorta, before the carina.
START_VESSEL_V2 = StartStates(count=16, depth_mm=(40.0, 50.0), bend_pull_mm=(0.0, 1.5), settle_s=0.5, seed=0)


def scripted_actuation(rng: np.random.Generator) -> list[np.ndarray]:
    """From the start pose (offsets from its actuation): steer towards a branch while inserting 10-25 mm into the
    funnel, then bend the tip onto the iliac's wall and insert to its end.

    Under the flow the tip does not always enter the branch it is steered to; the generator labels each target
    with the branch it ends in and balances the lists.
    """
    cable = 1 if rng.random() < 0.5 else 3  # C2 bends towards +z (upper), C4 towards -z (lower)
    steer = np.zeros(5)
    steer[:4] = random_bend_pulls(rng, 0.0, 1.0)  # a sideways pull spreads targets around the lumen
    steer[cable] += rng.uniform(2.5, 5.0)
    steer[4] = rng.uniform(10.0, 25.0)
    final = steer.copy()
    final[cable] += rng.uniform(1.5, 3.5)  # presses the tip's front onto the iliac's wall
    final[4] = rng.uniform(95.0, 140.0)  # to 115-165 mm of drive travel (the stroke clips the rest)
    return [steer, final]


ENTRY = register_anatomy(
    AnatomyEntry(
        name="vessel_v2",
        env_id="JEDP/Vessel-v2",
        make=make_vessel_v2,
        # Stomach-v2's 72 decisions (18 s): twice the `jacobian` controller's NS p90 here is 64 (32;
        # benchmarks/results/vessel_v2_calibration.md), and one horizon for both v2 envs keeps fine-tuning simple.
        max_episode_steps=72,
        insertion_max_mm=ROBOT_VESSEL_V1.insertion_max_mm,
        robot=ROBOT_VESSEL_V1,
        env_kwargs={**ENV_KWARGS_V2, "start": START_VESSEL_V2, "sim": SIM_VESSEL_V2},
        scripted_actuation=scripted_actuation,
        scripted_from_start=True,
        min_target_separation_mm=5.0,
        targets_on_wall_mm=2.0,
        targets_file="vessel_v2.json",
        hyperparams="JEDP/Vessel-v0",
        branches=BRANCHES,
        tissue_young_modulus=VesselV2Config().tissue.young_modulus,
    )
)
