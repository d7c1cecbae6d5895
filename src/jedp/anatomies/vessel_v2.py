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
with the tip in the aorta (``START_VESSEL_V2``: 20-45 mm of drive travel, the tip 24-49 mm past the sheath, in
the aorta's first 60 mm, before the carina; a bend pull of 0-1.5 mm in a random direction; 0.5 s at rest under
the pulsation), reached by a scripted insertion that is not navigation and is stored once per process
(``jedp.sim.start_states``).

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
lists): a passive link on the vessel's wall at the end of 77 % of its steps (52 % of its successful episodes'
steps; Vessel-v1: 40 %); no unstable episode and no tip outside the lumen in 200; NS median 20 (p90 32),
navigation time 5.0 s. **SR 83 % in the upper iliac but 55 % in the lower**, against the v2 issue's >= 80 % in
each: the controller enters the wrong iliac from the aorta and, a resolved-rate controller, cannot back out. Which
branch it enters leans on the start: from the 8 starts whose bend pull has a C2 (+z) part (0.07-0.94 mm) it
reaches the lower iliac in 17 of 58 episodes, from the other 8 in 38 of 42 (the upper: 40 / 50 and 43 / 50); but
starts bent only out of the bifurcation plane (C1 / C3) do no better (lower 60 %, upper 77 %, 60 episodes). Also
tried (30 episodes each on list A): straight starts 67 %, starts at 10-30 mm 67 %, v1's 60 ms clock 63 %, the
resolved-rate error capped at 10 / 25 mm per decision 57 / 73 %. The same harness on Vessel-v1 gives 63 % (its
committed 90 % came from 20 episodes; the v1 study's controllers reached ~69 % there). The non-oracle
``jacobian-physical`` (physical probes inside the decision, collisions on) reaches the lower iliac in 88 % and the
upper in 74 % (``vessel_v2_calibration_physical.md``): neither controller reaches 80 % in both branches.
Deeper, barely bent starts (``--start-depth-mm LO HI --start-bend-mm 0.5``, 100 episodes each on the shipped
targets, ``vessel_v2_starts_*.md``) move the balance but do not close it: 40-50 mm, every start still in the
aorta, lower 66 % / upper 86 %; 40-55 mm lower 74 % / upper 90 %, but two of its 16 starts already lie in an
iliac (not "in the parent vessel"; with targets regenerated from those starts it gave 83 / 81 % over 200).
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
START_VESSEL_V2 = StartStates(count=16, depth_mm=(20.0, 45.0), bend_pull_mm=(0.0, 1.5), settle_s=0.5, seed=0)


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
