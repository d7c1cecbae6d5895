"""When did training converge? Computed from the logged episode curve.

Definition (written into every run's ``convergence.json``):

1. smooth the per-episode metric with a trailing moving average over ``window`` episodes
   (default: 5 % of the episodes, at least 10);
2. the plateau is the mean of the smoothed curve over the last ``tail_fraction`` (10 %) of the episodes;
3. the band is ``max(rel_band * |plateau|, range_band * (max - min of the smoothed curve))``
   (defaults 5 % and 10 %);
4. the run converged at the first episode after which the smoothed curve stays at or above
   ``plateau - band`` for good; the reported step is that episode's environment-step count.

This is the "steps to converge" of the paper (0.36M for JEDP-RL vs 1.12M for PPO-RL). A run that is
still rising at its end has its plateau at its last values, so the step reported is a lower bound of the
true convergence point, and ``converged`` is False when the last quarter still climbs by more than a band.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np


@dataclass
class Convergence:
    metric: str
    converged_at_step: int | None
    converged: bool
    plateau: float
    band: float
    window: int
    n_episodes: int
    definition: str = "first step after which the smoothed curve stays >= plateau - band (jedp.runs.convergence)"

    def to_dict(self) -> dict:
        return asdict(self)


def smooth(values: np.ndarray, window: int) -> np.ndarray:
    """Trailing moving average (the first points average what exists so far)."""
    v = np.asarray(values, float)
    c = np.cumsum(np.insert(v, 0, 0.0))
    idx = np.arange(1, len(v) + 1)
    lo = np.maximum(idx - window, 0)
    return (c[idx] - c[lo]) / (idx - lo)


def detect_convergence(
    steps: np.ndarray,
    values: np.ndarray,
    *,
    metric: str = "episode_reward",
    window: int | None = None,
    tail_fraction: float = 0.1,
    rel_band: float = 0.05,
    range_band: float = 0.10,
) -> Convergence:
    steps = np.asarray(steps)
    values = np.asarray(values, float)
    n = len(values)
    if n == 0:
        return Convergence(metric, None, False, float("nan"), float("nan"), 0, 0)
    window = window or max(10, n // 20)
    s = smooth(values, window)
    tail = max(1, int(np.ceil(tail_fraction * n)))
    plateau = float(s[-tail:].mean())
    band = float(max(rel_band * abs(plateau), range_band * (s.max() - s.min()), 1e-9))
    below = np.nonzero(s < plateau - band)[0]
    first = 0 if len(below) == 0 else int(below[-1]) + 1
    first = min(first, n - 1)
    quarter = max(1, n // 4)
    still_rising = (s[-1] - s[-quarter]) > band
    return Convergence(metric, int(steps[first]), not still_rising, plateau, band, int(window), n)
