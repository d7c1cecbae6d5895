"""Statistics over seeds with rliable: stratified-bootstrap CIs, IQM, probability of improvement, verdicts.

Every CI is rliable's (``rliable.library.get_interval_estimates``, percentile method): runs are seeds and
tasks are the evaluation's targets where per-target scores exist, so seeds are resampled within each
target (a stratified bootstrap); a quantity with one number per seed (convergence, episode length) is one
task. Seeds are few, so verdicts need ``MIN_SEEDS`` of them: with 3 seeds a bootstrap CI excludes zero
whenever the three differences share a sign.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np
from rliable import library as rly
from rliable import metrics as rlm

#: Seed of numpy's global RNG during every bootstrap. rliable resamples with ``np.random.choice`` (its
#: ``random_state`` only reaches arch, which deprecates it), so seeding that RNG makes a report
#: deterministic; the caller's RNG state is restored afterwards.
BOOTSTRAP_SEED = 0
#: Bootstrap replications per CI. rliable's default (50,000) would make a many-seed report take minutes;
#: 1000 keep the 2.5 % tails at 25 replications each, enough for cells shown to 1-2 digits.
REPS = 1000
#: Replications per training-curve band (one CI per grid point, all in one call).
CURVE_REPS = 500
CONFIDENCE = 0.95
#: With fewer seeds every verdict is "inconclusive (n < 5: ...)": 3 differences of one sign already give
#: a bootstrap CI that excludes zero, whatever their spread.
MIN_SEEDS = 5
#: The tables add the IQM from this many seeds on (below it the trimmed seeds would leave too few).
IQM_MIN_SEEDS = 3

NAN = float("nan")
Interval = tuple[float, float, float]
"""(point estimate, CI low, CI high); NaN CI where there are fewer than 2 seeds."""


@dataclass(frozen=True, eq=False)
class Scores:
    """One quantity over seeds, laid out for rliable's stratified bootstrap: seeds x targets.

    A seed's value is a weighted mean over its targets, ``sum_t num[s, t] / sum_t den[s, t]`` (``den``: the
    episodes the metric averages over at target t, e.g. all episodes for SR, the successful ones for NS),
    so the bootstrap estimates the very number a table cell shows (the evaluation's episode-weighted
    value, not a mean of per-target rates). A difference of two methods holds both sides (``sign`` +1 and
    -1), paired by seed. ``totals`` holds the seeds' own values (the cell's mean and the tie rule use them
    exactly); a NaN total marks a seed without a value.
    """

    num: np.ndarray
    """sides x seeds x targets."""
    den: np.ndarray
    """sides x seeds x targets."""
    sign: tuple[float, ...]
    totals: np.ndarray
    stratified: bool = False
    """True when the columns are targets; False for one column (a bootstrap over seeds only)."""

    @classmethod
    def per_seed(cls, values: Iterable[float | None]) -> Scores:
        """One number per seed (None or NaN: the seed has none)."""
        totals = np.array([NAN if v is None else float(v) for v in values], float)
        return cls(totals[None, :, None], np.ones((1, len(totals), 1)), (1.0,), totals)

    @classmethod
    def by_target(cls, num: np.ndarray, den: np.ndarray, totals: np.ndarray) -> Scores:
        """Seeds x targets numerators and denominators of one method's metric."""
        return cls(np.asarray(num, float)[None], np.asarray(den, float)[None], (1.0,), np.asarray(totals, float), True)

    @property
    def ok(self) -> np.ndarray:
        """Mask of the seeds with a value (finite total, finite parts, episodes on every side)."""
        parts = np.isfinite(self.num).all(axis=(0, 2)) & np.isfinite(self.den).all(axis=(0, 2))
        return np.isfinite(self.totals) & parts & (self.den.sum(axis=2) > 0).all(axis=0)

    @property
    def n(self) -> int:
        """How many seeds have a value."""
        return int(self.ok.sum())

    def __sub__(self, other: Scores) -> Scores:
        """Difference paired by seed; stratified where both sides have the same targets."""
        totals = self.totals - other.totals
        if self.stratified and other.stratified and self.num.shape[1:] == other.num.shape[1:]:
            sign = self.sign + tuple(-x for x in other.sign)
            return Scores(
                np.concatenate([self.num, other.num]), np.concatenate([self.den, other.den]), sign, totals, True
            )
        return Scores.per_seed(totals)


class _Resampled:
    """The statistic of one bootstrap replication, given the seeds x targets index matrix rliable drew.

    rliable's ``StratifiedBootstrap`` resamples seeds within each target; bootstrapping the matrix of
    seed indices (``ids[s, t] = s``) hands each replication its indices, so numerators and denominators
    (and both sides of a difference) are resampled together. Each resampled row is a pseudo-seed made of
    per-target outcomes; the statistic is the mean of the pseudo-seeds' values.
    """

    def __init__(self, s: Scores, ok: np.ndarray) -> None:
        self.num, self.den, self.sign = s.num[:, ok], s.den[:, ok], np.asarray(s.sign)
        self.cols = np.arange(self.num.shape[2])[None, :]

    def __call__(self, ids: np.ndarray) -> np.ndarray:
        rows = ids.astype(int)
        num = self.num[:, rows, self.cols].sum(axis=2)
        den = self.den[:, rows, self.cols].sum(axis=2)
        with np.errstate(invalid="ignore", divide="ignore"):
            values = (self.sign[:, None] * num / den).sum(axis=0)
        return np.array([np.nanmean(values) if np.isfinite(values).any() else NAN])


def as_scores(values: Scores | Iterable[float | None]) -> Scores:
    return values if isinstance(values, Scores) else Scores.per_seed(values)


@contextmanager
def fixed_seed(seed: int = BOOTSTRAP_SEED) -> Iterator[None]:
    """numpy's global RNG seeded for rliable's resampling, and restored afterwards."""
    state = np.random.get_state()
    np.random.seed(seed)
    try:
        yield
    finally:
        np.random.set_state(state)


_CACHE: dict[tuple, np.ndarray] = {}
_CACHE_SIZE = 4096


def _constant(*arrays: np.ndarray, seed_axis: int = 0) -> bool:
    """Every seed (index along ``seed_axis``) the same in every input: every resample is the data itself (a
    zero-width CI)."""
    return all(np.all(a == np.take(a, [0], axis=seed_axis)) for a in arrays)


def _ci(score: np.ndarray | list[np.ndarray], func: Callable, reps: int, key: tuple | None = None) -> np.ndarray:
    """rliable's 95 % percentile CI of ``func`` (2 x k: lows, highs) at the fixed seed.

    Each bootstrap costs ~0.1-0.3 s (arch's per-replication overhead) and the report asks for the same
    quantity more than once (a table cell, its claim, its comparison), so results are memoised by data
    (``key``, or the arrays themselves), statistic and replications.
    """
    arrays = score if isinstance(score, list) else [score]
    key = (func if key is None else type(func), reps, key or tuple((a.shape, a.tobytes()) for a in arrays))
    if key not in _CACHE:
        with fixed_seed():
            _, ci = rly.get_interval_estimates(
                {"x": score}, func, reps=reps, confidence_interval_size=CONFIDENCE, method="percentile"
            )
        if len(_CACHE) >= _CACHE_SIZE:
            _CACHE.clear()
        _CACHE[key] = np.asarray(ci["x"], float).reshape(2, -1)
    return _CACHE[key].copy()


def _iqm(x: np.ndarray) -> np.ndarray:
    return np.array([rlm.aggregate_iqm(x)])


def _curve_mean(x: np.ndarray) -> np.ndarray:
    """Mean over runs and tasks at every step (rliable's runs x tasks x steps layout)."""
    return x.mean(axis=(0, 1))


def interval(values: Scores | Iterable[float | None], reps: int = REPS) -> Interval:
    """Mean over seeds and its 95 % stratified-bootstrap CI (NaN CI with fewer than 2 seeds).

    Seeds whose parts are all equal make a zero-width CI: every resample is the data itself, so the
    bootstrap is skipped.
    """
    s = as_scores(values)
    ok = s.ok
    if not ok.any():
        return NAN, NAN, NAN
    mean = float(s.totals[ok].mean())
    n = int(ok.sum())
    if n < 2:
        return mean, NAN, NAN
    num, den = s.num[:, ok], s.den[:, ok]
    if _constant(num, den, seed_axis=1):
        return mean, mean, mean
    ids = np.repeat(np.arange(n, dtype=float)[:, None], num.shape[2], axis=1)
    key = (num.tobytes(), den.tobytes(), num.shape, s.sign)
    lo, hi = _ci(ids, _Resampled(s, ok), reps, key)[:, 0]
    return mean, float(lo), float(hi)


def _finite_rows(x: np.ndarray) -> np.ndarray:
    x = np.asarray(x, float)
    x = x[:, None] if x.ndim == 1 else x
    return x[np.isfinite(x).all(axis=1)]


def iqm(scores: np.ndarray, reps: int = REPS) -> Interval:
    """rliable's interquartile mean over seeds x targets (raw per-target scores) with its 95 % CI."""
    x = _finite_rows(scores)
    if len(x) == 0:
        return NAN, NAN, NAN
    point = float(rlm.aggregate_iqm(x))
    if len(x) < 2:
        return point, NAN, NAN
    if _constant(x):
        return point, point, point
    lo, hi = _ci(x, _iqm, reps)[:, 0]
    return point, float(lo), float(hi)


def _poi_pairs(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """rliable's ``probability_of_improvement``, vectorised for the bootstrap replications.

    Per target, the Mann-Whitney U of x over y divided by n_x * n_y is P(x > y) + P(x = y) / 2 over all
    (x-seed, y-seed) pairs; rliable's shortcut of 0.5 for identical columns is the same number. rliable
    calls scipy once per target and replication (seconds per CI); ``tests/test_stats.py`` checks the two
    agree.
    """
    gt = (x[:, None, :] > y[None, :, :]).mean(axis=(0, 1))
    eq = (x[:, None, :] == y[None, :, :]).mean(axis=(0, 1))
    return np.array([np.mean(gt + 0.5 * eq)])


def probability_of_improvement(x: np.ndarray, y: np.ndarray, reps: int = REPS) -> Interval:
    """P(x > y), rliable's probability of improvement over seeds, averaged over targets, with its 95 % CI.

    ``x`` and ``y`` are seeds x targets (higher is better; pass negated scores where lower is). The point
    estimate is rliable's own function; the CI resamples each method's seeds independently within each
    target (rliable's ``StratifiedIndependentBootstrap``). Targets missing for either method are dropped.
    """
    x, y = _finite_rows(x), _finite_rows(y)
    if len(x) == 0 or len(y) == 0 or x.shape[1] != y.shape[1]:
        return NAN, NAN, NAN
    point = float(rlm.probability_of_improvement(x, y))
    if len(x) < 2 or len(y) < 2:
        return point, NAN, NAN
    if _constant(x, y):
        return point, point, point
    lo, hi = _ci([x, y], _poi_pairs, reps)[:, 0]
    return point, float(lo), float(hi)


def band(curves: np.ndarray, reps: int = CURVE_REPS) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """Mean curve over seeds (rows) and its pointwise 95 % bootstrap band (None with one seed).

    rliable's sample-efficiency layout (runs x tasks x steps, one task): each grid point's seeds are
    resampled independently, as rliable does for its curves.
    """
    y = np.asarray(curves, float)
    mean = y.mean(axis=0)
    if len(y) < 2:
        return mean, None, None
    if _constant(y):
        return mean, mean.copy(), mean.copy()
    lo, hi = _ci(y[:, None, :], _curve_mean, reps)
    return mean, lo, hi


def fmt_interval(iv: Interval, digits: int = 1) -> str:
    """ "m" or "m [lo, hi]"; "n/a" without a value."""
    m, lo, hi = iv
    if not np.isfinite(m):
        return "n/a"
    if not np.isfinite(lo):
        return f"{m:.{digits}f}"
    return f"{m:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"


def cell(values: Scores | Iterable[float | None], digits: int = 1) -> str:
    """A table cell: the mean over seeds, with its 95 % CI in brackets where there are >= 2 seeds."""
    return fmt_interval(interval(values), digits)


def verdict(diffs: Scores | Iterable[float | None], direction: int) -> str:
    """Does the per-seed difference (JEDP-RL minus the other) have the claimed sign (+1 / -1)?

    "supported" only when its 95 % CI excludes zero in that direction, "contradicted" when it excludes
    zero the other way, "inconclusive" otherwise; always "inconclusive (n < 5: n = k)" with fewer than
    ``MIN_SEEDS`` seeds. A tie (every difference exactly 0, e.g. 0 % vs 0 % SR at a tiny budget) is never
    support, not even for a ">=" claim: the paper's claims are that JEDP-RL does better.
    """
    s = as_scores(diffs)
    n = s.n
    if n == 0:
        return "no data"
    tie = bool(np.all(s.totals[s.ok] == 0))
    if n < MIN_SEEDS:
        return f"inconclusive (n < {MIN_SEEDS}: n = {n}" + (", tie)" if tie else ")")
    if tie:
        return "inconclusive (tie: every difference 0)"
    _, lo, hi = interval(s)
    if lo * direction > 0 and hi * direction > 0:
        return "supported"
    if lo * direction < 0 and hi * direction < 0:
        return "contradicted"
    return "inconclusive (CI spans 0)"


def rule_text() -> str:
    """The verdict rule as the report states it (the same rule as ``verdict``)."""
    return (
        "A verdict is **supported** only when the 95 % CI of the per-seed difference (JEDP-RL minus the other "
        "method, paired by seed) excludes zero in the paper's direction, **contradicted** when it excludes zero "
        f"the other way, and **inconclusive** otherwise. With fewer than {MIN_SEEDS} seeds every verdict is "
        f"**inconclusive (n < {MIN_SEEDS})**, whatever the numbers: with 3 seeds a bootstrap CI excludes zero "
        "whenever the three differences share a sign. A tie (every difference exactly 0) is never support."
    )


def method_text(stratified: bool) -> str:
    """How the CIs were computed, for the report's header: which quantities are stratified by target."""
    strata = (
        "tasks = the evaluation's targets: seeds are resampled within each target, and a resampled seed's "
        "value is its targets' episode-weighted mean, as the evaluation's own value is"
        if stratified
        else "one task: these results hold no per-target metrics, so seeds are resampled as a whole"
    )
    return (
        "Cells: the mean over seeds; with >= 2 seeds, a 95 % stratified-bootstrap CI in brackets "
        f"(rliable `get_interval_estimates`, percentile, {REPS} replications, numpy seed {BOOTSTRAP_SEED}; "
        f"runs = seeds, {strata}). Training and fine-tuning quantities (steps to convergence, NS after "
        "convergence, episode length, branch SR) have one number per seed and are resampled over seeds. "
        "One seed gives its value with no CI. "
        f"From {IQM_MIN_SEEDS} seeds on the tables add rliable's IQM over seeds x targets. "
        "P(JEDP-RL > X) is rliable's `probability_of_improvement` (per target over seed pairs, averaged over "
        "targets; with one seed, over targets only) with its CI from rliable's independent stratified bootstrap."
    )
