"""Reference trajectories: a fixed action sequence per env whose physics is recorded once and checked after.

``reference_trajectory(env_id)`` resets the env (seed 0) and steps ``REFERENCE_STEPS`` uniform random actions
(numpy seed 0), with JEDP-RL's probing on when ``probing`` (its physical probes run between the steps). It
returns a SHA-256 over every step's ``(time, qpos, qvel)`` bytes, one over what the learner sees (observation,
reward, and the info's distance, path lengths and tip), and the tip's path (mm). On the machine
and versions a reference was made with (``jedp.runs.machine.NUMERICS_KEYS``), a trajectory must match it
bit for bit; elsewhere the tip path's first ``CROSS_HOST_STEPS`` steps must agree within ``CROSS_HOST_TOL_MM``
(contact-rich episodes differ in the last bits between CPUs and MuJoCo versions, and contact amplifies them:
MuJoCo 4.0.1 against 4.2.0 on one host, the tips of the probing case part by 1e-4 mm after 8 steps and by
0.15 mm after 23, while the first 5 steps agree within 1e-7 mm in every case).
``scripts/make_reference_trajectories.py`` writes the references; ``tests/test_reference_trajectories.py``
checks them.
"""

from __future__ import annotations

import hashlib
from typing import Any

import gymnasium as gym
import numpy as np

REFERENCE_STEPS = 40
#: Tip-path agreement required over the first ``CROSS_HOST_STEPS`` on a machine without a bit-exact
#: reference (mm): far below any physics change (the tip moves millimetres in 5 random steps), and 1000x the
#: last-bit drift measured between MuJoCo versions.
CROSS_HOST_TOL_MM = 1e-4
CROSS_HOST_STEPS = 5
#: (env id, JEDP-RL probing on): the anatomies whose physics v0 and v1 must keep, and the probing path.
CASES = (
    ("JEDP/Stomach-v0", False),
    ("JEDP/Vessel-v0", False),
    ("JEDP/Stomach-v1", False),
    ("JEDP/Vessel-v1", False),
    ("JEDP/Stomach-v1", True),
)


def case_key(env_id: str, probing: bool) -> str:
    return f"{env_id}{' + probing' if probing else ''}"


def reference_trajectory(env_id: str, probing: bool = False) -> dict[str, Any]:
    """``{"sha256": ..., "sha256_seen": ..., "tip_mm": [[x, y, z], ...]}`` of the reference action sequence in
    ``env_id``."""
    import jedp  # noqa: F401  (registers the envs)
    from jedp.methods import get_method

    env = get_method("jedp").make_env(env_id, {}, {}) if probing else gym.make(env_id)
    env.reset(seed=0)
    u = env.unwrapped
    rng = np.random.default_rng(0)
    digest, seen = hashlib.sha256(), hashlib.sha256()
    tips = []
    for action in rng.uniform(-1.0, 1.0, (REFERENCE_STEPS, 5)).astype(np.float32):
        obs, reward, terminated, truncated, info = env.step(action)
        d = u.data
        for arr in (np.array([d.time]), d.qpos, d.qvel):
            digest.update(np.ascontiguousarray(arr, dtype=np.float64).tobytes())
        seen.update(np.ascontiguousarray(obs).tobytes())
        keys = ("distance_mm", "path_length_mm", "path_per_decision_mm", "probe_path_mm")
        numbers = [reward, *(info[k] for k in keys), *info["tip_mm"]]
        seen.update(np.array(numbers, dtype=np.float64).tobytes())
        tips.append([float(x) for x in u.physics.tip_pos_mm])
        if terminated or truncated:
            env.reset()
    env.close()
    return {"sha256": digest.hexdigest(), "sha256_seen": seen.hexdigest(), "tip_mm": tips}
