"""Target lists shipped as data (``jedp/data/targets/{anatomy}.json``) and how they are generated.

Every target is a tip position the robot actually reached in simulation: the generator drives the real
environment with a scripted actuation (recorded with the target), with the anatomy's motion switched off,
and keeps the final tip position if it lies in a green zone and at least ``min_separation_mm`` from every
other target. The first 10 accepted targets form ``targetlist_A`` (training), the next 10 ``targetlist_B``
(evaluation): one seed, one spatial distribution, no overlap.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from importlib import resources
from pathlib import Path

import numpy as np

TARGET_SEED = 20250101
LIST_SIZE = 10
#: Least distance between any two targets. In the stomach their 3 mm success spheres never overlap;
#: a vessel branch is only ~6 mm wide, so there targets may share part of a success sphere.
MIN_SEPARATION_MM = {"stomach": 7.0, "vessel": 3.0}


@dataclass(frozen=True)
class Target:
    position_mm: tuple[float, float, float]
    branch: str | None
    actuation_mm: tuple[float, ...]
    """Final commanded actuation (C1..C4, M in mm) of the script that reached it."""


def data_path(anatomy: str) -> Path:
    return Path(str(resources.files("jedp") / "data" / "targets" / f"{anatomy}.json"))


def load_target_lists(anatomy: str) -> dict[str, list[Target]]:
    """Load ``{"A": [...], "B": [...]}`` for an anatomy (``stomach`` or ``vessel``)."""
    path = data_path(anatomy)
    if not path.exists():
        raise FileNotFoundError(f"no target lists for {anatomy!r} at {path}; run `jedp targets --anatomy {anatomy}`")
    raw = json.loads(path.read_text())
    return {
        key: [Target(tuple(t["position_mm"]), t["branch"], tuple(t["actuation_mm"])) for t in raw[key]]
        for key in ("A", "B")
    }


def resolve_target_list(anatomy: str, target_list: str | np.ndarray) -> tuple[np.ndarray, list[str | None]]:
    """Positions (n x 3, mm) and branch labels for ``"A"``, ``"B"`` or an explicit array of positions."""
    if isinstance(target_list, str):
        key = target_list.upper().removeprefix("TARGETLIST_")
        if key not in ("A", "B"):
            raise ValueError(f"target_list must be 'A', 'B' or an (n, 3) array of mm positions, got {target_list!r}")
        targets = load_target_lists(anatomy)[key]
        return np.array([t.position_mm for t in targets], float), [t.branch for t in targets]
    arr = np.asarray(target_list, float)
    if arr.ndim != 2 or arr.shape[1] != 3 or len(arr) == 0:
        raise ValueError(f"an explicit target_list must be a finite (n, 3) array in mm, got shape {arr.shape}")
    finite = np.isfinite(arr).all(axis=1)
    if not finite.all():
        i = int(np.flatnonzero(~finite)[0])
        n_bad = int((~finite).sum())
        more = f" ({n_bad} non-finite rows)" if n_bad > 1 else ""
        raise ValueError(f"target_list must be finite (mm positions), got non-finite row {i}: {arr[i].tolist()}{more}")
    return arr, [None] * len(arr)


def _scripted_actuation(anatomy: str, rng: np.random.Generator) -> list[np.ndarray]:
    """Waypoints of actuation (C1..C4, M in mm) for one target-generating episode."""
    if anatomy == "stomach":
        pulls = np.zeros(4)
        # Bend in a random direction: split the pull between two neighbouring cables.
        ang = rng.uniform(0, 2 * np.pi)
        mag = rng.uniform(0.5, 5.5)
        k = int(ang // (np.pi / 2)) % 4
        frac = (ang % (np.pi / 2)) / (np.pi / 2)
        pulls[k] = mag * (1 - frac)
        pulls[(k + 1) % 4] = mag * frac
        depth = rng.uniform(0.0, 40.0)
        return [np.concatenate([pulls, [depth]])]
    if anatomy == "vessel":
        # Insert to the bifurcation, steer into a branch, then advance along it.
        up = rng.random() < 0.5
        cable = 1 if up else 3
        pull = rng.uniform(2.5, 5.0)
        first = rng.uniform(28.0, 34.0)
        second = first + rng.uniform(15.0, 45.0)
        steer = np.zeros(5)
        steer[cable] = pull
        # A small lateral pull spreads targets across the branch lumen.
        steer[rng.choice([0, 2])] = rng.uniform(0.0, 3.0)
        steer[4] = first
        final = steer.copy()
        final[cable] = pull * rng.uniform(0.3, 0.8)
        final[4] = second
        return [np.array([0, 0, 0, 0, first]), steer, final]
    raise ValueError(f"unknown anatomy {anatomy!r}")


def generate_target_lists(anatomy: str, *, seed: int = TARGET_SEED, max_tries: int = 600, progress: bool = False):
    """Generate targetlist_A and targetlist_B for ``anatomy`` by driving the real environment."""
    from jedp.envs.endoscope_env import make_anatomy_env

    env = make_anatomy_env(anatomy, peristalsis_scale=0.0, target_list=np.zeros((1, 3)))
    rng = np.random.default_rng(seed)
    gains = env.action_gains_mm
    accepted: list[Target] = []
    zones = env.physics.anatomy.green_zones
    min_sep = MIN_SEPARATION_MM[anatomy]
    counts = {z.branch: 0 for z in zones}
    for _ in range(max_tries):
        if len(accepted) == 2 * LIST_SIZE:
            break
        env.reset(seed=int(rng.integers(2**31)))
        waypoints = _scripted_actuation(anatomy, rng)
        for wp in waypoints:
            # Move at the largest allowed action until the waypoint is reached, then let it settle.
            for _ in range(400):
                delta = (wp - env.physics.actuation_mm) / gains
                if np.abs(delta).max() < 1e-9:
                    break
                env.step(np.clip(delta, -0.4, 0.4).astype(np.float32))
            for _ in range(10):
                env.step(np.zeros(5, np.float32))
        tip = env.physics.tip_pos_mm.copy()
        zone = next((z for z in zones if z.contains(tip)), None)
        if zone is None:
            continue
        branch = env.physics.anatomy.branch_of(tip)
        if zone.branch is not None and branch != zone.branch:
            continue
        # Balance branches so each list holds both.
        if zone.branch is not None and counts[zone.branch] >= LIST_SIZE:
            continue
        if any(np.linalg.norm(tip - np.array(t.position_mm)) < min_sep for t in accepted):
            continue
        counts[zone.branch] += 1
        accepted.append(
            Target(tuple(round(float(x), 3) for x in tip), branch, tuple(round(float(x), 4) for x in waypoints[-1]))
        )
        if progress:
            print(f"  target {len(accepted):2d}: {np.round(tip, 1)} {branch or ''}")
    env.close()
    if len(accepted) < 2 * LIST_SIZE:
        raise RuntimeError(f"only {len(accepted)} reachable targets found for {anatomy} in {max_tries} tries")
    if zones[0].branch is not None:
        # Interleave branches so that A and B each hold 5 upper and 5 lower.
        by = {b: [t for t in accepted if t.branch == b] for b in counts}
        mixed = [t for pair in zip(*by.values(), strict=True) for t in pair]
        accepted = mixed
    return {"A": accepted[:LIST_SIZE], "B": accepted[LIST_SIZE:]}


def write_target_lists(anatomy: str, lists: dict[str, list[Target]], path: Path | None = None) -> Path:
    path = path or data_path(anatomy)
    payload = {
        "anatomy": anatomy,
        "seed": TARGET_SEED,
        "generator": "jedp targets (jedp.envs.targets.generate_target_lists)",
        "units": "mm, world frame (origin at the end of the entry guide)",
        "A": [asdict(t) for t in lists["A"]],
        "B": [asdict(t) for t in lists["B"]],
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(payload, indent=1) + "\n")
    return path
