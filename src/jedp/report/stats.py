"""Statistics over seeds: bootstrap CIs, table cells and claim verdicts."""

from __future__ import annotations

import numpy as np


def bootstrap_ci(values, n_boot: int = 2000, seed: int = 0) -> tuple[float, float, float]:
    """Mean and 95 % bootstrap CI of the mean over seeds (NaN CI with fewer than 2 finite values)."""
    v = np.asarray([x for x in values if x is not None and np.isfinite(x)], float)
    if len(v) == 0:
        return float("nan"), float("nan"), float("nan")
    if len(v) == 1:
        return float(v[0]), float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    means = rng.choice(v, size=(n_boot, len(v)), replace=True).mean(axis=1)
    lo, hi = np.percentile(means, [2.5, 97.5])
    return float(v.mean()), float(lo), float(hi)


def cell(values, digits: int = 1) -> str:
    """A table cell: the mean over seeds, with its 95 % CI in brackets where there is one."""
    m, lo, hi = bootstrap_ci(values)
    if not np.isfinite(m):
        return "n/a"
    if not np.isfinite(lo):
        return f"{m:.{digits}f}"
    return f"{m:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"


def verdict(diffs, direction: int) -> str:
    """Does the per-seed difference (jedp - ppo) have the claimed sign (+1 / -1)?

    A tie (every difference exactly 0, e.g. 0 % vs 0 % SR at a tiny budget) is never support, not even for a
    ">=" claim: the paper's claims are that JEDP-RL does better, and equal numbers show no such thing.
    """
    m, lo, hi = bootstrap_ci(diffs)
    if not np.isfinite(m):
        return "no data"
    finite = [d for d in diffs if d is not None and np.isfinite(d)]
    n = len(finite)
    if all(d == 0 for d in finite):
        return "not supported (tie" + (", 1 seed, no CI)" if n == 1 else ")")
    if n == 1:
        return ("supported" if m * direction > 0 else "not supported") + " (1 seed, no CI)"
    if (lo * direction > 0) and (hi * direction > 0):
        return "supported"
    if (lo * direction < 0) and (hi * direction < 0):
        return "contradicted"
    return "inconclusive (CI spans 0)"
