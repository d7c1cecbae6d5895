"""The anatomy registry: everything the rest of the package needs to know about an anatomy, in one entry."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from jedp.sim.anatomy import Anatomy
from jedp.sim.physics import SimConfig
from jedp.sim.robot import RobotConfig, random_bend_pulls  # noqa: F401  (re-exported: the anatomies' scripts)


@dataclass(frozen=True)
class AnatomyEntry:
    """One anatomy: how to build it, its env, its targets and its training settings."""

    name: str
    """Registry key (``jedp targets --anatomy NAME``)."""
    env_id: str
    """The Gymnasium id it is registered under (``import jedp`` registers every entry)."""
    make: Callable[..., Anatomy]
    """``make(peristalsis_scale=1.0, tissue_young_modulus=None) -> Anatomy``: the two knobs the study varies."""
    max_episode_steps: int
    """Episode length (RL steps) of the registered env."""
    insertion_max_mm: float
    """Insertion range of the robot in this anatomy."""
    scripted_actuation: Callable[[np.random.Generator], list[np.ndarray]] | None = None
    """Waypoints (C1..C4, M in mm) of one target-generating episode (``jedp targets``)."""
    scripted_from_start: bool = False
    """The scripted waypoints are offsets from the episode's start actuation (anatomies whose episodes start
    inside the organ, ``EndoscopeEnv(start=...)``), not absolute actuations from the un-inserted pose."""
    target_reach_mm: tuple[float, float] | None = None
    """If set, a generated target lies within this range of distances (mm) from the episode's start tip."""
    min_target_separation_mm: float = 7.0
    """Least distance between any two generated targets."""
    targets_on_wall_mm: float | None = None
    """If set, targets sit on the mucosa: each is generated within this distance of a wall patch's surface
    with the anatomy moving, stored with that patch, and moves with it. None: targets fixed in space,
    generated with the anatomy still."""
    min_target_motion_mm: float = 0.0
    """Targets on the mucosa: least peak-to-peak motion of the target's patch under the free wall motion at
    scale 1 (so that peristalsis moves every target by more than the success radius)."""
    targets_file: str | None = None
    """Target lists: a file name under ``jedp/data/targets/``, or an absolute path; None: explicit arrays only."""
    hyperparams: str | None = None
    """Entry of ``jedp/data/ppo.yml`` to train with (default: ``env_id``)."""
    branches: tuple[str, ...] = ()
    """Branch labels of the targets, in report order (empty for unbranched anatomies)."""
    tissue_young_modulus: float | None = None
    """Default wall Young's modulus (Pa), shown in the CLI's help."""
    robot: RobotConfig | None = None
    """The robot this anatomy is navigated with (default: ``RobotConfig`` with ``insertion_max_mm``)."""
    env_kwargs: Mapping[str, Any] = field(default_factory=dict)
    """Defaults for ``EndoscopeEnv``'s keyword arguments (e.g. ``insertion_gain_mm``), overridable by the user."""

    def robot_config(self) -> RobotConfig:
        return self.robot or RobotConfig(insertion_max_mm=self.insertion_max_mm)

    def sim_config(self) -> SimConfig:
        """The env's default time stepping (``env_kwargs["sim"]``, else ``SimConfig()``)."""
        return self.env_kwargs.get("sim") or SimConfig()

    def targets_path(self) -> Path | None:
        if self.targets_file is None:
            return None
        path = Path(self.targets_file)
        return path if path.is_absolute() else Path(str(resources.files("jedp") / "data" / "targets" / path))

    @property
    def hyperparams_key(self) -> str:
        return self.hyperparams or self.env_id


ANATOMIES: dict[str, AnatomyEntry] = {}


def register_anatomy(entry: AnatomyEntry) -> AnatomyEntry:
    """Add an anatomy; ``jedp.envs.register_envs()`` then registers its env id with Gymnasium."""
    clash = next((e for e in ANATOMIES.values() if e.env_id == entry.env_id and e.name != entry.name), None)
    if clash is not None:
        raise ValueError(f"env id {entry.env_id!r} already belongs to anatomy {clash.name!r}")
    ANATOMIES[entry.name] = entry
    return entry


def get_anatomy(name: str) -> AnatomyEntry:
    try:
        return ANATOMIES[name]
    except KeyError:
        raise ValueError(f"unknown anatomy {name!r}; registered: {', '.join(ANATOMIES)}") from None


def anatomy_of_env(env_id: str) -> AnatomyEntry:
    """The entry registered under a Gymnasium id."""
    for entry in ANATOMIES.values():
        if entry.env_id == env_id:
            return entry
    raise ValueError(f"no anatomy is registered as {env_id!r}; registered: {[e.env_id for e in ANATOMIES.values()]}")


def knob_factory(anatomy_cls: type[Anatomy], config_cls: type) -> Callable[..., Anatomy]:
    """``AnatomyEntry.make`` for an anatomy built from a config with ``peristalsis_scale`` and ``tissue``."""

    def make(peristalsis_scale: float = 1.0, tissue_young_modulus: float | None = None) -> Anatomy:
        cfg = config_cls(peristalsis_scale=peristalsis_scale)
        if tissue_young_modulus is not None:
            cfg = replace(cfg, tissue=replace(cfg.tissue, young_modulus=tissue_young_modulus))
        return anatomy_cls(cfg)

    make.__name__ = f"make_{anatomy_cls.name}"
    return make
