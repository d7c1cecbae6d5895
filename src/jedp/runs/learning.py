"""Learning to thresholds and plateau, from a run's training success curve.

The rule (the statistics issue's; the report's convergence claim depends on it):

1. smooth the per-episode success flag with a trailing mean over ``SMOOTH_FRACTION`` (10 %) of the run's
   episodes, at least ``SMOOTH_MIN`` (20);
2. the run is **at plateau** when the smoothed SR at its end differs by less than ``PLATEAU_DRIFT`` (0.05,
   absolute) from its value at 80 % of the steps, *and* the smoothed SR over the last 20 % of the steps
   varies by less than ``PLATEAU_RANGE`` (0.10, max - min), so that a collapse is not a plateau;
3. for every threshold in ``THRESHOLDS`` (0.5, 0.8, 0.9) the first step at which the smoothed SR reaches
   it; a run that never does is censored at its budget (``None``, shown as "> budget");
4. a run at plateau **converged** at the first step at which its smoothed SR came within ``PLATEAU_DRIFT``
   of its plateau level (the mean smoothed SR over the last 20 % of the steps).

The budget is the run's last logged step unless given (a run's episodes end at or just before it).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from jedp.runs.convergence import smooth

THRESHOLDS = (0.5, 0.8, 0.9)
SMOOTH_FRACTION = 0.10
SMOOTH_MIN = 20
#: The last part of the steps the plateau rule looks at (its start is the "80 % of the steps" point).
TAIL_FRACTION = 0.20
PLATEAU_DRIFT = 0.05
PLATEAU_RANGE = 0.10


@dataclass(frozen=True)
class Learning:
    """One run's learning summary (``learning``)."""

    budget: int
    episodes: int
    window: int
    end: float
    """Smoothed SR at the last episode."""
    at_80: float
    """Smoothed SR at the last episode within 80 % of the steps."""
    tail_range: float
    """max - min of the smoothed SR over the last 20 % of the steps."""
    at_plateau: bool
    plateau: float
    """Mean smoothed SR over the last 20 % of the steps."""
    reached: dict[float, int | None]
    """First step at which the smoothed SR reached each threshold; None: not within the budget (censored)."""
    converged_at: int | None
    """At plateau: the first step within ``PLATEAU_DRIFT`` of the plateau level; None otherwise."""

    def to_dict(self) -> dict:
        out = asdict(self)
        out["reached"] = {f"{k:g}": v for k, v in self.reached.items()}
        return out


def smooth_success(success: np.ndarray) -> tuple[np.ndarray, int]:
    """The smoothed success curve and its window (``SMOOTH_FRACTION`` of the episodes, >= ``SMOOTH_MIN``)."""
    v = np.asarray(success, float)
    window = max(SMOOTH_MIN, int(np.ceil(SMOOTH_FRACTION * len(v))))
    return smooth(v, window), window


def learning(steps: np.ndarray, success: np.ndarray, budget: int | None = None) -> Learning | None:
    """The run's plateau, threshold steps and convergence step; None without episodes."""
    steps = np.asarray(steps, float)
    if len(steps) == 0:
        return None
    if budget is None:
        budget = int(steps[-1])
    s, window = smooth_success(success)
    cut = (1.0 - TAIL_FRACTION) * budget
    before = np.nonzero(steps <= cut)[0]
    at_80 = float(s[before[-1]]) if len(before) else float("nan")
    tail = s[steps > cut] if np.any(steps > cut) else s[-1:]
    tail_range = float(tail.max() - tail.min())
    end = float(s[-1])
    at_plateau = bool(np.isfinite(at_80) and abs(end - at_80) < PLATEAU_DRIFT and tail_range < PLATEAU_RANGE)
    plateau = float(tail.mean())

    def first(level: float) -> int | None:
        hit = np.nonzero(s >= level - 1e-12)[0]
        return int(steps[hit[0]]) if len(hit) else None

    converged = first(plateau - PLATEAU_DRIFT) if at_plateau else None
    return Learning(
        budget=int(budget),
        episodes=len(s),
        window=window,
        end=end,
        at_80=at_80,
        tail_range=tail_range,
        at_plateau=at_plateau,
        plateau=plateau,
        reached={t: first(t) for t in THRESHOLDS},
        converged_at=converged,
    )


def tail_mean(steps: np.ndarray, values: np.ndarray, ok: np.ndarray, budget: int | None = None) -> float:
    """Mean of ``values`` over the episodes with ``ok`` in the last ``TAIL_FRACTION`` of the steps (NaN
    where there are none): e.g. the navigation steps of the successful episodes at the end of training."""
    steps = np.asarray(steps, float)
    if len(steps) == 0:
        return float("nan")
    budget = int(steps[-1]) if budget is None else budget
    pick = (steps > (1.0 - TAIL_FRACTION) * budget) & np.asarray(ok, bool)
    return float(np.mean(np.asarray(values, float)[pick])) if pick.any() else float("nan")
