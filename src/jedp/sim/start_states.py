"""Where an episode starts: a scripted insertion into the anatomy, run once per process and cached.

The v0 and v1 envs start every episode with a straight robot at the entry guide, so most of an episode is
straight insertion. The v2 anatomies start inside the organ, as the paper's navigations do: the scope is
already inserted to a depth and bent by a pull drawn from documented ranges. Reaching that pose is a scripted
insertion (the drive and cables slewing at their top speeds, then a settling time), which is not navigation:
it is run once for a small set of start states, stored, and restored at reset (one ``mj_setState``), so a
reset stays cheaper than an episode.

Each start state is a pure function of (model, ``StartStates``, its index): its wall-motion phase, depth and
bend are drawn from ``np.random.default_rng([seed, index])``. The set is cached per process, keyed by the
anatomy's, robot's and time stepping's configurations, so the envs of one vec env share it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from jedp.sim.physics import EndoscopePhysics, PhysicsState
from jedp.sim.robot import random_bend_pulls


@dataclass(frozen=True)
class StartStates:
    """The documented range an episode's start pose is drawn from (``EndoscopeEnv(start=...)``)."""

    count: int = 16
    """How many start states are stored; each reset restores one, drawn from the env's ``np_random``."""
    depth_mm: tuple[float, float] = (60.0, 90.0)
    """Insertion depth (mm of drive travel from the un-inserted pose), uniform in this range."""
    bend_pull_mm: tuple[float, float] = (0.0, 2.0)
    """Net cable pull bending the tip in a uniformly random direction (mm), uniform in this range."""
    settle_s: float = 0.5
    """Simulated time the robot rests at the start pose after the drive and cables arrive."""
    seed: int = 0
    """Seed of the start poses (state ``i`` draws from ``default_rng([seed, i])``)."""

    def __post_init__(self) -> None:
        if not (isinstance(self.count, int) and self.count >= 1):
            raise ValueError(f"StartStates.count must be an integer >= 1, got {self.count!r}")
        for name in ("depth_mm", "bend_pull_mm"):
            lo, hi = getattr(self, name)
            if not (math.isfinite(lo) and math.isfinite(hi) and 0 <= lo <= hi):
                raise ValueError(f"StartStates.{name} must be a range 0 <= low <= high, got {(lo, hi)!r}")
        if not (math.isfinite(self.settle_s) and self.settle_s >= 0):
            raise ValueError(f"StartStates.settle_s must be finite and >= 0, got {self.settle_s!r}")


@dataclass(frozen=True)
class StartState:
    """One stored start: the physics state and the pose it was scripted to."""

    physics: PhysicsState
    actuation_mm: np.ndarray
    """Commanded C1..C4 pulls and insertion depth (mm) at the start."""
    tip_mm: np.ndarray
    """Tip position at the start (world, mm)."""


_CACHE: dict[str, tuple[StartState, ...]] = {}


def _key(physics: EndoscopePhysics, cfg: StartStates) -> str:
    anatomy = physics.anatomy
    return repr((type(anatomy).__qualname__, getattr(anatomy, "cfg", None), physics.robot_cfg, physics.sim_cfg, cfg))


def start_states(physics: EndoscopePhysics, cfg: StartStates) -> tuple[StartState, ...]:
    """The start states of ``cfg`` for this physics (scripted on first use, then cached).

    Leaves ``physics`` wherever the last script left it: the caller restores one of the states.
    """
    key = _key(physics, cfg)
    states = _CACHE.get(key)
    if states is None:
        states = _CACHE[key] = tuple(scripted_start(physics, cfg, i) for i in range(cfg.count))
    return states


def scripted_start(physics: EndoscopePhysics, cfg: StartStates, index: int) -> StartState:
    """Insert and bend to start pose ``index``: from the un-inserted pose at its own wall-motion phase, the
    drive and cables slew at their top speeds to the pose, then the robot rests ``settle_s``."""
    rng = np.random.default_rng([cfg.seed, index])
    physics.reset(time_offset_s=float(rng.uniform(0.0, physics.anatomy.motion_period_s)))
    depth = float(rng.uniform(*cfg.depth_mm))
    pulls = random_bend_pulls(rng, *cfg.bend_pull_mm)
    physics.set_actuation(pulls, depth)
    robot = physics.robot_cfg
    travel_s = max(depth / robot.insertion_speed_mm_s, float(pulls.max(initial=0.0)) / robot.cable_speed_mm_s)
    dt = physics.sim_cfg.timestep_s
    for _ in range(int(math.ceil((travel_s + cfg.settle_s) / dt / physics.sim_cfg.substeps))):
        if not physics.step():
            raise RuntimeError(
                f"the scripted insertion to start state {index} went unstable ({physics.unstable_reason}); "
                f"narrow StartStates' ranges (depth {depth:.1f} mm, pulls {np.round(pulls, 2).tolist()} mm)"
            )
    physics.tip_path_mm = 0.0
    return StartState(physics.save_state(), physics.actuation_mm.copy(), physics.tip_pos_mm.copy())
