"""Run a policy through episodes: single episodes, or the paper's 10,000-step acquisition sequence.

A policy is any callable ``obs -> action``; one with a ``reset()`` method hears of every new episode.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import gymnasium as gym
import numpy as np

from jedp.evaluate.metrics import Episode

Policy = Callable[[np.ndarray], np.ndarray]


@dataclass
class SequenceResult:
    episodes: list[Episode]
    steps_run: int
    incomplete_steps: int
    """Steps of the last episode cut off by the step budget (not counted in the metrics)."""
    tip_paths: list[np.ndarray] = field(default_factory=list)


def run_episode(
    env: gym.Env,
    policy: Policy,
    *,
    target_index: int | None = None,
    seed: int | None = None,
    max_steps: int | None = None,
    record_tip: bool = False,
):
    """Run one episode; return (Episode or None if cut by ``max_steps``, steps, tip path array)."""
    options = {} if target_index is None else {"target_index": target_index}
    obs, info = env.reset(seed=seed, options=options)
    reset = getattr(policy, "reset", None)
    if reset is not None:
        reset()  # controllers keep per-episode state (see jedp.controllers.Controller)
    base = env.unwrapped
    tips = [base.physics.tip_pos_mm.copy()] if record_tip else []
    steps = 0
    while True:
        if max_steps is not None and steps >= max_steps:
            return None, steps, np.array(tips)
        obs, _, terminated, truncated, info = env.step(policy(obs))
        steps += 1
        if record_tip:
            tips.append(base.physics.tip_pos_mm.copy())
        if terminated or truncated:
            break
    ep = Episode(
        target_index=int(info["target_index"]),
        success=bool(info["is_success"]),
        final_error_mm=float(info["distance_mm"]),
        steps=steps,
        path_mm=float(info["path_length_mm"]),
        probe_path_mm=float(info.get("probe_path_mm", 0.0)),
        branch=info.get("branch"),
        unstable=bool(info.get("sim_unstable", False)),
        path_per_decision_mm=float(info.get("path_per_decision_mm", float("nan"))),
        final_tip_mm=None if "tip_mm" not in info else tuple(float(x) for x in info["tip_mm"]),
        probe_share=float(info.get("probe_share", float("nan"))),
        time_s=float(info.get("episode_time_s", float("nan"))),
    )
    return ep, steps, np.array(tips)


def run_sequence(
    env: gym.Env,
    policy: Policy,
    *,
    total_steps: int = 10_000,
    seed: int = 0,
    n_targets: int | None = None,
    record_tips: int = 0,
    progress=None,
) -> SequenceResult:
    """Episodes back to back, targets cycled 0, 1, ..., n-1, 0, ... until ``total_steps`` RL steps ran."""
    n = n_targets or len(env.unwrapped.target_positions_mm)
    episodes: list[Episode] = []
    paths: list[np.ndarray] = []
    used = 0
    k = 0
    while used < total_steps:
        ep, steps, tips = run_episode(
            env,
            policy,
            target_index=k % n,
            seed=seed if k == 0 else None,
            max_steps=total_steps - used,
            record_tip=k < record_tips,
        )
        used += steps
        if progress is not None:
            progress(steps)
        if ep is None:
            return SequenceResult(episodes, used, steps, paths)
        episodes.append(ep)
        if k < record_tips:
            paths.append(tips)
        k += 1
    return SequenceResult(episodes, used, 0, paths)
