"""The package's architecture: imports only run downward, and an anatomy is one entry in one registry."""

from __future__ import annotations

import ast
from pathlib import Path

import gymnasium as gym
import mujoco
import numpy as np

import jedp
from jedp.anatomies import ANATOMIES, AnatomyEntry, register_anatomy
from jedp.sim.anatomy import Anatomy, GreenZone
from jedp.sim.walls import TissueConfig, add_guide_tube, add_ring_patches

PACKAGE = Path(jedp.__file__).parent
#: Sub-packages from the bottom up; a module may import its own sub-package and those below it only.
LAYERS = (
    ("sim",),
    ("anatomies",),
    ("envs",),
    ("jacobian",),
    ("methods", "controllers"),
    ("runs",),
    ("train", "evaluate"),
    ("study",),
    ("report",),
    ("cli",),
)
LAYER = {pkg: i for i, group in enumerate(LAYERS) for pkg in group}


def _imports(path: Path) -> set[str]:
    """Every ``jedp.*`` module a file imports, at module level or inside functions."""
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.startswith("jedp.")}
        elif isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("jedp."):
            # ``from jedp.sim import materials`` imports the module jedp.sim.materials.
            for alias in node.names:
                sub = f"{node.module}.{alias.name}"
                found.add(sub if _is_module(sub) else node.module)
    return found


def _is_module(name: str) -> bool:
    rel = Path(*name.split(".")[1:])
    return (PACKAGE / rel).with_suffix(".py").exists() or (PACKAGE / rel / "__init__.py").exists()


def _subpackage(module: str) -> str:
    return module.split(".")[1]


def test_every_subpackage_has_a_layer():
    subpackages = {p.name for p in PACKAGE.iterdir() if (p / "__init__.py").exists()}
    assert subpackages == set(LAYER), "add the new sub-package to LAYERS"


def test_imports_only_run_downward():
    upward = []
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE)
        if len(rel.parts) == 1:
            continue  # jedp/__init__.py registers the envs
        own = rel.parts[0]
        for module in _imports(path):
            other = _subpackage(module)
            if other != own and LAYER[other] >= LAYER[own]:
                upward.append(f"{rel} imports {module}")
    assert not upward, "imports that do not run downward:\n" + "\n".join(upward)


def test_no_import_cycles_between_modules():
    graph: dict[str, set[str]] = {}
    for path in PACKAGE.rglob("*.py"):
        rel = path.relative_to(PACKAGE.parent).with_suffix("")
        name = ".".join(rel.parts).removesuffix(".__init__")
        graph[name] = {m for m in _imports(path) if m != name}
    state: dict[str, int] = {}

    def visit(node: str, trail: list[str]) -> None:
        state[node] = 1
        for nxt in graph.get(node, ()):
            if nxt not in graph:
                continue
            if state.get(nxt) == 1:
                raise AssertionError("import cycle: " + " -> ".join([*trail, node, nxt]))
            if nxt not in state:
                visit(nxt, [*trail, node])
        state[node] = 2

    for node in sorted(graph):
        if node not in state:
            visit(node, [])


# ---------------------------------------------------------------- a new anatomy, defined here
class Pipe(Anatomy):
    """A straight compliant tube: the smallest anatomy, defined outside the package."""

    name = "test_pipe"
    motion_period_s = 2.0

    def __init__(self, peristalsis_scale: float = 1.0, tissue_young_modulus: float | None = None) -> None:
        super().__init__()
        self.tissue = TissueConfig(young_modulus=tissue_young_modulus or 3000.0)
        self.scale = peristalsis_scale

    def build(self, spec: mujoco.MjSpec) -> None:
        add_guide_tube(spec, name="guide", start_m=np.array([-0.12, 0, 0]), end_m=np.zeros(3), inner_radius_mm=7.0)
        for i in range(4):
            add_ring_patches(
                spec,
                self.patches,
                self.tissue,
                prefix=f"pipe_r{i}",
                center_m=np.array([0.01 + 0.02 * i, 0.0, 0.0]),
                tangent=np.array([1.0, 0.0, 0.0]),
                outward=np.array([0.0, 0.0, 1.0]),
                radius_fn=lambda angle: 15.0,
                n_around=8,
                arc_mm=10.0 + 20.0 * i,
                spacing_mm=20.0,
            )

    def wall_motion_basis_m(self) -> np.ndarray:
        return np.full((1, len(self.patches.joint_names)), 1e-3 * self.scale)

    def wall_motion_signals(self, t_s):
        return np.sin(2 * np.pi * np.asarray(t_s, float) / self.motion_period_s)[..., None]

    @property
    def green_zones(self) -> tuple[GreenZone, ...]:
        return (GreenZone((50.0, 0.0, 0.0), 10.0),)


def test_a_new_anatomy_trains_through_jedp_train_with_no_package_file_edited(tmp_path):
    from jedp.envs import register_envs
    from jedp.runs import read_episodes
    from jedp.train import TrainConfig, train

    entry = AnatomyEntry(
        name="test_pipe",
        env_id="JEDPTest/Pipe-v0",
        make=Pipe,
        max_episode_steps=20,
        insertion_max_mm=40.0,
        hyperparams="JEDP/Stomach-v0",  # borrow the study's PPO settings
    )
    register_anatomy(entry)
    try:
        register_envs()
        env = gym.make("JEDP/Pipe-v0".replace("JEDP", "JEDPTest"), target_list=[[55.0, 0.0, 0.0]])
        assert env.spec.max_episode_steps == 20
        assert env.unwrapped.robot_cfg.insertion_max_mm == 40.0
        env.close()
        cfg = TrainConfig(
            method="ppo",
            env_id=entry.env_id,
            steps=512,
            n_envs=1,
            out=str(tmp_path),
            env_kwargs={"target_list": [[55.0, 0.0, 0.0]]},
        )
        run = train(cfg, progress_bar=False)
        assert (run / "model.zip").exists()
        rows = read_episodes(run / "episodes.csv")
        assert rows and all(r["length"] <= 20 for r in rows)  # the anatomy's episode length holds
    finally:
        ANATOMIES.pop("test_pipe", None)
        gym.registry.pop(entry.env_id, None)
