"""How the shipped target lists are generated (``jedp targets``).

Every target is a tip position the robot actually reached in simulation: the generator drives the real
environment with the anatomy's scripted actuation (recorded with the target), with the anatomy's motion
switched off, and keeps the final tip position if it lies in a green zone and at least the anatomy's
``min_target_separation_mm`` from every other target. The first 10 accepted targets form ``targetlist_A``
(training), the next 10 ``targetlist_B`` (evaluation): one seed, one spatial distribution, no overlap.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path

import numpy as np

from jedp.anatomies import get_anatomy
from jedp.envs.endoscope_env import AnatomyEnv
from jedp.envs.layout import ACTION_LIMIT
from jedp.envs.targets import LIST_KEYS, Target

TARGET_SEED = 20250101
LIST_SIZE = 10


def generate_target_lists(anatomy: str, *, seed: int = TARGET_SEED, max_tries: int = 1500, progress: bool = False):
    """Generate targetlist_A and targetlist_B for ``anatomy`` by driving the real environment."""
    found = reachable_targets(anatomy, 2 * LIST_SIZE, seed=seed, max_tries=max_tries, progress=progress)
    accepted = [t for t, _ in found]
    zones = get_anatomy(anatomy).make().green_zones
    if zones[0].branch is not None:
        # Interleave branches so that A and B each hold 5 upper and 5 lower.
        by = {z.branch: [t for t in accepted if t.branch == z.branch] for z in zones}
        accepted = [t for pair in zip(*by.values(), strict=True) for t in pair]
    return {"A": accepted[:LIST_SIZE], "B": accepted[LIST_SIZE:]}


def reachable_targets(
    anatomy: str,
    count: int,
    *,
    seed: int = TARGET_SEED,
    max_tries: int = 1500,
    reach_mm: tuple[float, float] | str | None = "entry",
    script: Callable[[np.random.Generator], list[np.ndarray]] | None = None,
    progress: bool = False,
) -> list[tuple[Target, float]]:
    """``count`` targets the scripted actuation reaches, each with its distance (mm) from the episode's start tip.

    ``reach_mm``: the accepted range of that distance (``"entry"``: the anatomy's ``target_reach_mm``; None: any).
    ``script``: the waypoint script (default: the anatomy's ``scripted_actuation``).
    """
    entry = get_anatomy(anatomy)
    script = script or entry.scripted_actuation
    if script is None:
        raise ValueError(f"anatomy {anatomy!r} has no scripted actuation to generate targets with")
    reach = entry.target_reach_mm if reach_mm == "entry" else reach_mm
    on_wall = entry.targets_on_wall_mm
    # Targets on the mucosa are reached with the anatomy moving; fixed targets (v0) with it still.
    env = AnatomyEnv(anatomy, peristalsis_scale=1.0 if on_wall else 0.0, target_list=np.zeros((1, 3)))
    rng = np.random.default_rng(seed)
    gains = env.action_gains_mm
    accepted: list[tuple[Target, float]] = []
    zones = env.physics.anatomy.green_zones
    min_sep = entry.min_target_separation_mm
    # Branched anatomies: each list holds both branches equally.
    per_branch = count // len(zones) if zones[0].branch is not None else count
    counts = {z.branch: 0 for z in zones}
    for _ in range(max_tries):
        if len(accepted) == count:
            break
        env.reset(seed=int(rng.integers(2**31)))
        start_tip = env.physics.tip_pos_mm.copy()
        waypoints = script(rng)
        if entry.scripted_from_start:  # offsets from the stored start pose the episode began at
            # An offset can pass the drive's or a cable's stroke: the waypoint is where the clipped actuation stops.
            lo, hi = env.actuation_limits_mm
            waypoints = [np.clip(env.physics.actuation_mm + wp, lo, hi) for wp in waypoints]
        for wp in waypoints:
            # Move at the largest allowed action until the waypoint is reached, then let it settle.
            for _ in range(400):
                delta = (wp - env.physics.actuation_mm) / gains
                if np.abs(delta).max() < 1e-9:
                    break
                env.step(np.clip(delta, -ACTION_LIMIT, ACTION_LIMIT).astype(np.float32))
            for _ in range(10):
                env.step(np.zeros(5, np.float32))
        tip = env.physics.tip_pos_mm.copy()
        zone = next((z for z in zones if z.contains(tip)), None)
        if zone is None:
            continue
        distance = float(np.linalg.norm(tip - start_tip))
        if reach is not None and not reach[0] <= distance <= reach[1]:
            continue
        patch = None
        if on_wall:
            patch, gap_mm = nearest_patch(env.physics, tip)
            if gap_mm > on_wall or free_motion_mm(env.physics, patch) < entry.min_target_motion_mm:
                continue
            # Stored at the patch's rest position; the env moves it with the patch.
            tip = (
                tip
                - patch_axis_mm(env.physics, patch) * env.physics.data.qpos[env.physics.model.joint(patch).qposadr[0]]
            )
        branch = env.physics.anatomy.branch_of(tip)
        if zone.branch is not None and branch != zone.branch:
            continue
        if zone.branch is not None and counts[zone.branch] >= per_branch:
            continue
        if any(np.linalg.norm(tip - np.array(t.position_mm)) < min_sep for t, _ in accepted):
            continue
        counts[zone.branch] += 1
        target = Target(
            tuple(round(float(x), 3) for x in tip),
            branch,
            tuple(round(float(x), 4) for x in waypoints[-1]),
            patch,
        )
        accepted.append((target, distance))
        if progress:
            print(f"  target {len(accepted):2d}: {np.round(tip, 1)} {branch or ''}")
    env.close()
    if len(accepted) < count:
        raise RuntimeError(f"only {len(accepted)} reachable targets found for {anatomy} in {max_tries} tries")
    return accepted


def patch_axis_mm(physics, joint: str) -> np.ndarray:
    """World direction (mm per m of joint travel) in which a wall patch's slide joint moves it."""
    m = physics.model
    j = m.joint(joint).id
    body = m.jnt_bodyid[j]
    return physics.data.xmat[body].reshape(3, 3) @ m.jnt_axis[j] * 1e3


def free_motion_mm(physics, joint: str) -> float:
    """Peak-to-peak travel (mm) of a wall patch under the anatomy's sinusoidal wall motion, robot absent."""
    column = physics.anatomy.wall_motion_basis_m()[:, physics.anatomy.patches.joint_names.index(joint)]
    return 2e3 * float(np.linalg.norm(column))


def nearest_patch(physics, point_mm: np.ndarray) -> tuple[str, float]:
    """The wall patch (its slide joint) whose capsule surface is nearest to a point, and the gap in mm."""
    m, d = physics.model, physics.data
    best, best_gap = "", np.inf
    p = np.asarray(point_mm) * 1e-3
    for q in physics.wall_qpos:
        j = int(np.flatnonzero(m.jnt_qposadr == q)[0])
        body = m.jnt_bodyid[j]
        for g in np.flatnonzero(m.geom_bodyid == body):
            axis = d.geom_xmat[g].reshape(3, 3)[:, 2]
            half = m.geom_size[g, 1]
            c = d.geom_xpos[g]
            u = float(np.clip(np.dot(p - c, axis), -half, half))
            gap = float(np.linalg.norm(p - (c + u * axis)) - m.geom_size[g, 0]) * 1e3
            if gap < best_gap:
                best, best_gap = m.joint(j).name, gap
    return best, best_gap


def _record(target: Target) -> dict:
    """A target as stored: fixed targets (no patch) keep v0's format."""
    record = asdict(target)
    if record["patch"] is None:
        del record["patch"]
    return record


def write_target_lists(anatomy: str, lists: dict[str, list[Target]], path: Path | None = None) -> Path:
    path = path or get_anatomy(anatomy).targets_path()
    payload = {
        "anatomy": anatomy,
        "seed": TARGET_SEED,
        "generator": "jedp targets (jedp.envs.target_generation.generate_target_lists)",
        "units": "mm, world frame (origin at the end of the entry guide)",
        **{key: [_record(t) for t in lists[key]] for key in LIST_KEYS},
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(payload, indent=1) + "\n")
    return path
