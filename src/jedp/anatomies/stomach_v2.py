"""The stomach of ``JEDP/Stomach-v2``: v1's stomach on the paper's clock, with episodes that start in the body.

The anatomy is v1's (``jedp.anatomies.stomach_v1``: the same geometry, wall patches, overtube and
peristaltic force, every number with its source there). What changes is the task around it:

**Time: the paper's 4 Hz decisions.** The paper: "The SOFA scene operated at 40 Hz, while the simulation
training rate was maintained at 4 Hz", with "six collision detection cycles per training iteration". One
decision therefore spans 10 scene cycles of 25 ms, 250 ms of simulated time (``env.unwrapped.dt == 0.25``,
render fps 4). We read the six collision cycles as JEDP-RL's probing: five exploratory moves and the return
move of one 25 ms cycle each (``probe_period_s=0.025``), 150 ms, **inside** the decision; the action then holds
for the remaining 100 ms (``EndoscopeEnv(probes_in_decision=True)``). PPO-RL's action holds for all 250 ms. So
every method's decision lasts 250 ms and sees the same peristalsis (in v1 a JEDP-RL decision lasted 180 ms
against PPO-RL's 60 ms). v1's 60 ms reading ("6 cycles of 10 ms") was ours, and wrong.

**Speed.** The action gains are v1's scaled by 250 / 60, so the drive's and the cables' top speeds in mm/s stay
what v1 allows: at the action limit 0.4 the drive inserts 8.33 mm per decision (20.83 mm per unit; v1: 2 mm per
60 ms, 33.3 mm/s, under the drive's 40 mm/s) and a cable pulls 1.67 mm (4.17 mm per unit; v1: 0.4 mm per 60 ms,
6.7 mm/s, under the cables' 20 mm/s). The paper's probe ``dA = 0.05`` is in action units, so a probe moves the
drive by 1.04 mm and a cable by 0.21 mm.

**Reach.** An episode starts with the scope inside the stomach body (``START_V2``: insertion depth 25-45 mm,
a bend pull of 0-1.5 mm in a random direction, then 0.5 s at rest), reached by a scripted insertion that is not
navigation and is stored once per process (``jedp.sim.start_states``; 16 poses, each at its own peristaltic
phase). Targets lie on the moving mucosa of v1's green zones (the J-bend and the antrum), 100-130 mm from the
tip of the start they were generated from (``TARGET_REACH_MM``). That band was chosen by measurement
(``benchmarks/v2_reach_calibration.py``, ``benchmarks/results/v2_reach_calibration.md``) so that the
``jacobian`` controller's successful episodes take 20-40 decisions on median, the paper's 26-32.5 navigation
steps: at v1's speeds it reaches targets 40-100 mm away in a median 9-15 decisions, 100-130 mm away in 21
(90th percentile 34); on the shipped targetlist_B SR 98 %, NS median 22. The paper's targets lie about 20 mm
from where its navigations start (trajectory lengths of 19.6 / 21.4 mm); at v1's drive speed even targets
40-60 mm away take the controller only 9 decisions, so NS and TL cannot both match the paper's here: we match NS
(the issue's criterion) and report TL beside the paper's, several times longer. **Episode limit**: 72 decisions
(18 s), about twice that 90th percentile.

**Cost.** A v2 decision holds 4.2x v1's simulated time, so v2 makes a simulated second cheaper by its time
stepping (``SIM_V2``), each choice measured on the same contact states as v1's setting
(``benchmarks/v2_step_cost.py``, ``benchmarks/results/v2_step_cost.md``): a 6.25 ms step (1.23x), the longest
``benchmarks/solver_accuracy.py`` keeps in v1's accuracy class (8.33 ms does not over three decisions); a dense
constraint Jacobian (1.40x with it: ~30 constraint rows on 239 DOFs, where MuJoCo's sparse path, its default from
60 DOFs, is slower); MuJoCo's broadphase instead of v1's 4,608 explicit robot-patch pairs (1.51x; the same
simulation bit for bit, cheaper than the pairs' loop in MuJoCo 4.2); and Newton instead of PGS (1.58x, quartiles
1.45-1.74, pooled over pressed, random-action and controller states; 1.43x on the ``jacobian`` controller's
states alone). Tip error p90 against Newton at 1 ms (``solver_accuracy_stomach_v2.md``): 0.89 mm after one
decision and 3.62 mm after three, against 0.78 / 3.04 mm for v1's setting and 0.96-1.06 / 5.2-5.4 mm at 8.33 ms.
Fewer PGS iterations save ~5 % (``env_throughput_v2_iterations.md``): the solve's cost is mostly its set-up.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import numpy as np

from jedp.anatomies.registry import AnatomyEntry, knob_factory, random_bend_pulls, register_anatomy
from jedp.anatomies.stomach_v1 import ROBOT_V1, SIM_V1, StomachV1, StomachV1Config
from jedp.sim.start_states import StartStates

#: v2's decision: the paper's 4 Hz.
DECISION_S = 0.25
#: v1's decision, whose mm/s v2 keeps.
V1_DECISION_S = 0.06
#: One probe (and the return move): one 25 ms scene cycle of the paper's 40 Hz scene.
PROBE_S = 0.025


class StomachV2(StomachV1):
    """v1's J-shaped stomach and green zones (the J-bend's and the antrum's wall)."""

    name = "stomach_v2"


make_stomach_v2 = knob_factory(StomachV2, StomachV1Config)

#: Time stepping at 250 ms per decision: a 6.25 ms step (4 per 25 ms probe, 40 per decision), Newton on a dense
#: constraint Jacobian (v1: PGS, sparse), v1's elliptic cone and 30 iterations, robot-patch contacts through
#: MuJoCo's broadphase (the same simulation as v1's explicit pairs, cheaper in MuJoCo 4.2): cheaper per
#: simulated second, its tip error in v1's accuracy class on v2's states
#: (``benchmarks/results/solver_accuracy_stomach_v2.md``; see "Cost" above).
SIM_V2 = replace(
    SIM_V1, control_period_s=DECISION_S, timestep_s=0.00625, solver="newton", jacobian="dense", wall_pairs=False
)
#: Where episodes start (``jedp.sim.start_states``): in the stomach body, the shaft on the greater curvature.
START_V2 = StartStates(count=16, depth_mm=(25.0, 45.0), bend_pull_mm=(0.0, 1.5), settle_s=0.5, seed=0)
#: Least and greatest distance (mm) of a generated target from the start's tip.
TARGET_REACH_MM = (100.0, 130.0)
_SCALE = DECISION_S / V1_DECISION_S
ENV_KWARGS_V2 = {
    "insertion_gain_mm": 5.0 * _SCALE,
    "tendon_gain_mm": 1.0 * _SCALE,
    "probe_period_s": PROBE_S,
    "probes_in_decision": True,
    "start": START_V2,
    "sim": SIM_V2,
}


def scripted_insertion(low_mm: float, high_mm: float) -> Callable[[np.random.Generator], list[np.ndarray]]:
    """A target script: from the start pose, insert further by ``low_mm``-``high_mm`` while bending in a random
    direction by 0.5-5 mm (one waypoint, as offsets from the start's actuation)."""

    def script(rng: np.random.Generator) -> list[np.ndarray]:
        pulls = random_bend_pulls(rng, 0.5, 5.0)
        return [np.concatenate([pulls, [rng.uniform(low_mm, high_mm)]])]

    return script


#: The targets' script: 60-150 mm further (shorter insertions end short of ``TARGET_REACH_MM``); the reach
#: calibration draws its candidates with ``scripted_insertion(20, 150)``.
scripted_actuation = scripted_insertion(60.0, 150.0)


ENTRY = register_anatomy(
    AnatomyEntry(
        name="stomach_v2",
        env_id="JEDP/Stomach-v2",
        make=make_stomach_v2,
        max_episode_steps=72,
        insertion_max_mm=ROBOT_V1.insertion_max_mm,
        robot=ROBOT_V1,
        env_kwargs=ENV_KWARGS_V2,
        scripted_actuation=scripted_actuation,
        scripted_from_start=True,
        target_reach_mm=TARGET_REACH_MM,
        min_target_separation_mm=7.0,
        targets_on_wall_mm=2.0,
        min_target_motion_mm=4.0,
        targets_file="stomach_v2.json",
        hyperparams="JEDP/Stomach-v0",
        tissue_young_modulus=StomachV1Config().tissue.young_modulus,
    )
)
