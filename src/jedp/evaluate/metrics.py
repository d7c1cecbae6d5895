"""The study's metrics, computed from per-episode records.

| metric | definition                                                                        |
|--------|-----------------------------------------------------------------------------------|
| SR     | success rate: fraction of episodes whose tip came within 3 mm of the target (%)    |
| AE     | average error: mean final tip-to-target distance over all episodes (mm)            |
| AE_success | the same over the successful episodes only: the paper's AE (under 3 mm even at  |
|        | 72 % SR) can only be this one                                                       |
| NS     | navigation steps: mean number of RL steps of the successful episodes               |
| NT     | navigation time: the same episodes' mean simulated seconds from reset to success   |
|        | (probes included: a v1 JEDP-RL decision lasts 180 ms, a v2 decision of every method 250 ms) |
| TL     | trajectory length: mean tip path length of the successful episodes (mm), summed over |
|        | every 5 ms substep, probes included; ``TL_probe`` is the probes' share              |
| TL_decision | the same, sampled once per RL decision (the tip after reset and after each step); |
|        | probes are not decisions. The paper's TL values fit this sampling                   |
| distinct_episodes | how many different trajectories the episodes held: unique (target, final tip |
|        | rounded to ``DISTINCT_TIP_MM``) pairs. Deterministic episodes of one target count once |

NS and TL are over successful episodes because they measure the cost of reaching a target (a failed
episode always runs to the time limit); ``NS_all``, ``TL_all`` and ``TL_decision_all`` over all episodes
are reported too. Sampling a path more coarsely can only shorten it, so ``TL_decision <= TL``.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass

import numpy as np

#: Resolution (mm) at which two episodes' final tips count as the same trajectory.
DISTINCT_TIP_MM = 0.01


@dataclass(frozen=True)
class Episode:
    target_index: int
    success: bool
    final_error_mm: float
    steps: int
    path_mm: float
    probe_path_mm: float = 0.0
    branch: str | None = None
    unstable: bool = False
    path_per_decision_mm: float = float("nan")
    """Tip path sampled once per RL decision (``info["path_per_decision_mm"]``); NaN where not recorded."""
    final_tip_mm: tuple[float, float, float] | None = None
    """The tip's absolute position at the episode's end (``info["tip_mm"]``)."""
    probe_share: float = float("nan")
    """Share of the episode's decisions that probed J (``info["probe_share"]``: JEDP wrappers; NaN without)."""
    time_s: float = float("nan")
    """Simulated seconds from reset to the episode's end (``info["episode_time_s"]``); NaN where not recorded."""

    def to_dict(self) -> dict:
        return asdict(self)


def _mean(values: Sequence[float]) -> float:
    return float(np.mean(values)) if len(values) else float("nan")


def distinct_episodes(episodes: Iterable[Episode], resolution_mm: float = DISTINCT_TIP_MM) -> int:
    """Number of different trajectories: unique (target, final tip rounded to ``resolution_mm``) pairs.

    Episodes without a recorded final tip count once per target (nothing tells them apart).
    """
    keys = set()
    for e in episodes:
        tip = None if e.final_tip_mm is None else tuple(np.round(np.asarray(e.final_tip_mm) / resolution_mm).tolist())
        keys.add((e.target_index, tip))
    return len(keys)


def summarize(episodes: Iterable[Episode]) -> dict[str, float]:
    eps = list(episodes)
    ok = [e for e in eps if e.success]
    out = {
        "episodes": len(eps),
        "SR": 100.0 * _mean([float(e.success) for e in eps]) if eps else float("nan"),
        "AE": _mean([e.final_error_mm for e in eps]),
        "AE_success": _mean([e.final_error_mm for e in ok]),
        "NS": _mean([e.steps for e in ok]),
        "NT": _mean([e.time_s for e in ok if np.isfinite(e.time_s)]),
        "TL": _mean([e.path_mm for e in ok]),
        "TL_probe": _mean([e.probe_path_mm for e in ok]),
        "NS_all": _mean([e.steps for e in eps]),
        "NT_all": _mean([e.time_s for e in eps if np.isfinite(e.time_s)]),
        "TL_all": _mean([e.path_mm for e in eps]),
        "TL_decision": _mean([e.path_per_decision_mm for e in ok]),
        "TL_decision_all": _mean([e.path_per_decision_mm for e in eps]),
        "probe_share": _mean([e.probe_share for e in eps if np.isfinite(e.probe_share)]),
        "distinct_episodes": distinct_episodes(eps),
        "unstable": int(sum(e.unstable for e in eps)),
    }
    return out


def per_target(episodes: Iterable[Episode]) -> dict[int, dict[str, float]]:
    eps = list(episodes)
    return {k: summarize([e for e in eps if e.target_index == k]) for k in sorted({e.target_index for e in eps})}


def per_branch(episodes: Iterable[Episode], branches: Sequence[str]) -> dict[str, dict[str, float]]:
    """SR etc. per branch (in the anatomy's order), plus the first-to-second success-rate ratio.

    For the vessel that is ``upper``, ``lower`` and ``ratio.upper_to_lower_SR``.
    """
    eps = [e for e in episodes if e.branch is not None]
    out: dict[str, dict[str, float]] = {b: summarize([e for e in eps if e.branch == b]) for b in branches}
    if len(branches) >= 2:
        (a, up), (b, lo) = ((n, out[n]["SR"]) for n in branches[:2])
        ratio = (up / lo) if lo and lo > 0 else float("inf") if up > 0 else float("nan")
        out["ratio"] = {f"{a}_to_{b}_SR": ratio}
    return out


def path_length(points_mm: np.ndarray) -> float:
    """Length of a polyline (n x 3, mm)."""
    p = np.asarray(points_mm, float)
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum()) if len(p) > 1 else 0.0
