"""Statistics with the seed as the unit: intervals, exact paired tests, Holm over pre-registered claims.

One training per seed plays every evaluation target, so a seed's targets share one policy and are
correlated: the unit of replication is the seed, never the (seed, target) pair. Every number here is
computed from one value per seed (a seed's value: the episode-weighted mean over its targets, exactly the
evaluation's own number), so resampling or permuting targets within seeds, which would build pseudo-seeds
out of several policies and shrink the spread, never happens.

- ``interval``: below ``BOOTSTRAP_MIN_SEEDS`` seeds the Student-t 95 % interval of the per-seed values (or
  of paired per-seed differences), n - 1 degrees of freedom; from there on rliable's percentile bootstrap
  over whole seeds (a seeds x 1 matrix). A bootstrap over 5 seeds has only 126 distinct resamples and its
  percentile interval excludes zero whenever all differences share a sign, whatever their spread.
- ``sign_flip_p``: the exact paired sign-flip permutation test (all 2^n sign patterns of the per-seed
  differences), one-sided. With n seeds no p-value can go below 2^-n.
- ``holm``: Holm's step-down adjustment over the primary claims, which are fixed in code
  (``jedp.report.claims.PRIMARY``) before any run; every other row is exploratory.
- ``iqm`` and ``probability_of_improvement``: rliable's, over seeds (one task), with whole-seed bootstrap CIs.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np
from rliable import library as rly
from rliable import metrics as rlm
from scipy import stats as sps

#: Seed of numpy's global RNG during every bootstrap. rliable resamples with ``np.random.choice`` (its
#: ``random_state`` only reaches arch, which deprecates it), so seeding that RNG makes a report
#: deterministic; the caller's RNG state is restored afterwards.
BOOTSTRAP_SEED = 0
#: Bootstrap replications per CI: enough for cells shown to 1-2 digits (25 replications in each 2.5 % tail).
REPS = 1000
CONFIDENCE = 0.95
#: From this many seeds on, a whole-seed bootstrap replaces the t-interval (below it the bootstrap's
#: few distinct resamples make its percentile interval too narrow).
BOOTSTRAP_MIN_SEEDS = 10
#: One-sided significance level of every test (the paper's direction, and the opposite one).
ALPHA = 0.05
#: The tables add the IQM from this many seeds on (below it the trimmed seeds would leave too few).
IQM_MIN_SEEDS = 3
#: Per-seed values are listed beside an interval up to this many seeds; more give their min-max.
SPREAD_LIST_MAX = 5
#: The sign-flip test enumerates all 2^n patterns up to this many seeds; above, ``SIGN_FLIP_DRAWS`` random
#: patterns at the fixed seed (an unbiased estimate, no longer exact).
SIGN_FLIP_EXACT_MAX = 20
SIGN_FLIP_DRAWS = 200_000

NAN = float("nan")
Interval = tuple[float, float, float]
"""(point estimate, CI low, CI high); NaN CI where there are fewer than 2 seeds."""


@dataclass(frozen=True, eq=False)
class Scores:
    """One quantity, one value per seed (NaN: the seed has none). ``a - b`` pairs two by seed."""

    values: np.ndarray

    @classmethod
    def per_seed(cls, values: Iterable[float | None]) -> Scores:
        return cls(np.array([NAN if v is None else float(v) for v in values], float))

    @property
    def ok(self) -> np.ndarray:
        """Mask of the seeds with a value."""
        return np.isfinite(self.values)

    @property
    def n(self) -> int:
        """How many seeds have a value."""
        return int(self.ok.sum())

    @property
    def finite(self) -> np.ndarray:
        """The seeds' values, missing ones dropped."""
        return self.values[self.ok]

    def __sub__(self, other: Scores) -> Scores:
        """Difference paired by seed (NaN where either side has no value)."""
        return Scores(self.values - other.values)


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


def _seed_bootstrap(arrays: list[np.ndarray], func: Callable, reps: int = REPS) -> np.ndarray:
    """rliable's 95 % percentile CI of ``func`` over seeds x 1 matrices (whole seeds resampled), at the
    fixed seed: (low, high)."""
    score = arrays if len(arrays) > 1 else arrays[0]
    with fixed_seed():
        _, ci = rly.get_interval_estimates(
            {"x": score}, func, reps=reps, confidence_interval_size=CONFIDENCE, method="percentile"
        )
    return np.asarray(ci["x"], float).reshape(-1)


def t_interval(x: np.ndarray) -> tuple[float, float]:
    """Student-t 95 % interval of the mean of ``x`` (n - 1 degrees of freedom)."""
    n = len(x)
    half = sps.t.ppf(0.5 + CONFIDENCE / 2, n - 1) * np.std(x, ddof=1) / math.sqrt(n)
    m = float(np.mean(x))
    return m - float(half), m + float(half)


def interval(values: Scores | Iterable[float | None]) -> Interval:
    """Mean over seeds and its 95 % interval over seeds (t below ``BOOTSTRAP_MIN_SEEDS``, else whole-seed
    bootstrap); NaN interval with fewer than 2 seeds, zero width where every seed has the same value."""
    x = as_scores(values).finite
    if len(x) == 0:
        return NAN, NAN, NAN
    mean = float(x.mean())
    if len(x) < 2:
        return mean, NAN, NAN
    if np.all(x == x[0]):
        return mean, mean, mean
    if len(x) < BOOTSTRAP_MIN_SEEDS:
        return (mean, *t_interval(x))
    lo, hi = _seed_bootstrap([x[:, None]], lambda s: np.array([s.mean()]))
    return mean, float(lo), float(hi)


def interval_method(n: int) -> str:
    """Which interval ``interval`` gives for ``n`` seeds."""
    if n < 2:
        return "none (one seed)"
    return "Student-t" if n < BOOTSTRAP_MIN_SEEDS else "whole-seed bootstrap"


def iqm(values: Scores | Iterable[float | None]) -> Interval:
    """rliable's interquartile mean of the per-seed values, with its whole-seed bootstrap 95 % CI."""
    x = as_scores(values).finite
    if len(x) == 0:
        return NAN, NAN, NAN
    point = float(rlm.aggregate_iqm(x[:, None]))
    if len(x) < 2:
        return point, NAN, NAN
    if np.all(x == x[0]):
        return point, point, point
    lo, hi = _seed_bootstrap([x[:, None]], lambda s: np.array([rlm.aggregate_iqm(s)]))
    return point, float(lo), float(hi)


def _poi_pairs(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """rliable's ``probability_of_improvement``, vectorised for the bootstrap replications.

    Per task (column), the Mann-Whitney U of x over y divided by n_x * n_y is P(x > y) + P(x = y) / 2 over
    all (x-seed, y-seed) pairs; rliable's shortcut of 0.5 for identical columns is the same number.
    ``tests/test_stats.py`` checks the two agree.
    """
    gt = (x[:, None, :] > y[None, :, :]).mean(axis=(0, 1))
    eq = (x[:, None, :] == y[None, :, :]).mean(axis=(0, 1))
    return np.array([np.mean(gt + 0.5 * eq)])


def probability_of_improvement(x: Scores | Iterable[float | None], y: Scores | Iterable[float | None]) -> Interval:
    """P(X > Y) over seed pairs (rliable's probability of improvement, one task) with its 95 % CI from
    rliable's independent bootstrap of each method's seeds. Pass negated scores where lower is better."""
    a, b = as_scores(x).finite, as_scores(y).finite
    if len(a) == 0 or len(b) == 0:
        return NAN, NAN, NAN
    point = float(rlm.probability_of_improvement(a[:, None], b[:, None]))
    if len(a) < 2 or len(b) < 2:
        return point, NAN, NAN
    if np.all(a == a[0]) and np.all(b == b[0]):
        return point, point, point
    lo, hi = _seed_bootstrap([a[:, None], b[:, None]], _poi_pairs)
    return point, float(lo), float(hi)


def band(curves: np.ndarray) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """Mean curve over seeds (rows) and its pointwise 95 % interval over seeds (``interval``'s rule,
    vectorised for the t case); None with one seed."""
    y = np.asarray(curves, float)
    mean = y.mean(axis=0)
    n = len(y)
    if n < 2:
        return mean, None, None
    if n < BOOTSTRAP_MIN_SEEDS:
        half = sps.t.ppf(0.5 + CONFIDENCE / 2, n - 1) * y.std(axis=0, ddof=1) / math.sqrt(n)
        return mean, mean - half, mean + half
    with fixed_seed():
        _, ci = rly.get_interval_estimates(
            {"x": y[:, None, :]}, lambda s: s.mean(axis=(0, 1)), reps=REPS // 2, method="percentile"
        )
    lo, hi = np.asarray(ci["x"], float)
    return mean, lo, hi


# ---------------------------------------------------------------------------------------------- tests
def sign_flip_p(diffs: Scores | Iterable[float | None], direction: int) -> float:
    """One-sided exact paired sign-flip permutation p-value of the mean per-seed difference.

    Under the null the sign of each seed's difference is a fair coin; p is the share of the 2^n sign
    patterns whose mean is at least as far in ``direction`` (+1: greater, -1: smaller) as the observed one
    (zeros stay zero). NaN without a seed. Above ``SIGN_FLIP_EXACT_MAX`` seeds, random patterns estimate it.
    """
    d = as_scores(diffs).finite
    n = len(d)
    if n == 0:
        return NAN
    if n <= SIGN_FLIP_EXACT_MAX:
        signs = np.array(list(itertools.product((1.0, -1.0), repeat=n)))
    else:
        signs = np.random.default_rng(BOOTSTRAP_SEED).choice((1.0, -1.0), size=(SIGN_FLIP_DRAWS, n))
    means = direction * (signs @ d) / n
    observed = direction * d.mean()
    tol = 1e-12 * max(1.0, float(np.abs(d).max()))
    return float(np.mean(means >= observed - tol))


def min_p(n: int) -> float:
    """The smallest one-sided p-value an exact sign-flip test over ``n`` seeds can give: 2^-n."""
    return 2.0**-n


def holm(pvalues: Sequence[float]) -> list[float]:
    """Holm's step-down adjusted p-values (monotone, at most 1); a NaN p (an untested claim) counts as 1,
    so an untested claim still takes its place in the family."""
    p = np.array([1.0 if not np.isfinite(v) else float(v) for v in pvalues])
    m = len(p)
    order = np.argsort(p, kind="stable")
    adjusted = np.empty(m)
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (m - rank) * p[i]))
        adjusted[i] = running
    return adjusted.tolist()


def seeds_needed(n_claims: int, alpha: float = ALPHA) -> int:
    """The fewest seeds for which the sign-flip test's smallest p passes Holm's first step (alpha / m)."""
    return max(1, math.ceil(math.log2(n_claims / alpha)))


def significance_text(n: int, n_claims: int, alpha: float = ALPHA) -> str:
    """Whether any primary claim can reach significance with ``n`` seeds, and how many seeds it would take."""
    first = alpha / n_claims
    need = seeds_needed(n_claims, alpha)
    head = (
        f"n = {n}: the smallest one-sided p is 1/{2**n} = {min_p(n):.4g}; Holm over {n_claims} primary claims "
        f"needs {first:.4g} for its first step"
    )
    if min_p(n) <= first:
        return f"{head}: a primary claim can be supported when the seeds agree ({need} seeds are the fewest that can)."
    return (
        f"{head}: no primary claim can be supported with {n} seed{'s' if n != 1 else ''}; {need} seeds are the "
        "fewest that can "
        f"(1/{2**need} = {min_p(need):.4g})."
    )


def _tie(d: np.ndarray) -> bool:
    return len(d) > 0 and bool(np.all(d == 0))


def exploratory(diffs: Scores | Iterable[float | None], direction: int) -> str:
    """An exploratory row's verdict: its one-sided p-values (the paper's direction and against), no claim."""
    d = as_scores(diffs).finite
    if len(d) == 0:
        return "no data"
    if _tie(d):
        return "exploratory (tie: every difference 0)"
    return f"exploratory (p = {sign_flip_p(d, direction):.3g} for, {sign_flip_p(d, -direction):.3g} against)"


@dataclass(frozen=True)
class ClaimTest:
    """One primary claim's test: the per-seed differences and the paper's direction, or why it is untested."""

    diffs: Scores | None
    direction: int
    untested: str | None = None
    """Why the claim is not tested (e.g. "runs not at plateau"); None when it is."""

    def p(self, direction: int) -> float:
        if self.untested or self.diffs is None or self.diffs.n == 0 or _tie(self.diffs.finite):
            return NAN
        return sign_flip_p(self.diffs, direction)


def primary_verdicts(tests: Sequence[ClaimTest], alpha: float = ALPHA) -> list[str]:
    """Holm-adjusted verdicts over the whole primary family (untested claims count with p = 1).

    **supported** when the Holm-adjusted p in the paper's direction is <= ``alpha``, **contradicted** when
    the Holm-adjusted p of the opposite one-sided test is, **inconclusive** otherwise.
    """
    p_for = [t.p(t.direction) for t in tests]
    p_against = [t.p(-t.direction) for t in tests]
    h_for, h_against = holm(p_for), holm(p_against)
    out = []
    for t, pf, hf, ha in zip(tests, p_for, h_for, h_against, strict=True):
        if t.untested:
            out.append(f"not tested ({t.untested})")
        elif t.diffs is None or t.diffs.n == 0:
            out.append("no data")
        elif not np.isfinite(pf):
            out.append("inconclusive (tie: every difference 0)")
        elif hf <= alpha:
            out.append(f"supported (Holm p = {hf:.3g})")
        elif ha <= alpha:
            out.append(f"contradicted (Holm p = {ha:.3g})")
        else:
            out.append(f"inconclusive (Holm p = {hf:.3g} for, {ha:.3g} against)")
    return out


# ---------------------------------------------------------------------------------------------- text
def fmt_interval(iv: Interval, digits: int = 1) -> str:
    """ "m" or "m [lo, hi]"; "n/a" without a value."""
    m, lo, hi = iv
    if not np.isfinite(m):
        return "n/a"
    if not np.isfinite(lo):
        return f"{m:.{digits}f}"
    return f"{m:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"


def spread(values: Scores | Iterable[float | None], digits: int = 1) -> str:
    """The per-seed values ("a / b / c", n/a for a seed without one), or "min-max a-b" beyond
    ``SPREAD_LIST_MAX`` seeds; empty for one seed."""
    s = as_scores(values)
    if len(s.values) < 2:
        return ""
    if len(s.values) <= SPREAD_LIST_MAX:
        return " / ".join("n/a" if not np.isfinite(v) else f"{v:.{digits}f}" for v in s.values)
    x = s.finite
    return f"min-max {x.min():.{digits}f}-{x.max():.{digits}f}" if len(x) else "n/a"


def cell(values: Scores | Iterable[float | None], digits: int = 1) -> str:
    """A table cell: the mean over seeds, its 95 % interval in brackets (>= 2 seeds) and the per-seed spread."""
    iv = interval(values)
    text = fmt_interval(iv, digits)
    extra = spread(values, digits) if np.isfinite(iv[0]) else ""
    return f"{text} ({extra})" if extra else text


def rule_text(n_claims: int, n: int) -> str:
    """The verdict rule as the report states it (``primary_verdicts`` and ``exploratory``)."""
    return (
        f"Each claim is tested with an exact paired sign-flip permutation test over seeds (all 2^n sign "
        f"patterns of the per-seed differences, JEDP-RL minus the other method), one-sided in the paper's "
        f"direction, and the opposite one-sided test for **contradicted**. The {n_claims} **primary claims** "
        f"(marked *primary*) were fixed in code (`jedp.report.claims.PRIMARY`) before any run; their verdicts "
        f"are Holm-adjusted over the primary set at one-sided alpha = {ALPHA:g}: **supported** when the "
        f"adjusted p in the paper's direction is <= {ALPHA:g}, **contradicted** when the adjusted opposite p "
        f"is, **inconclusive** otherwise; a claim not tested counts as p = 1 in the family. Every other row is "
        f"**exploratory**: its interval and both one-sided p-values, no verdict. "
        f"{significance_text(n, n_claims)} A tie (every difference exactly 0) is never support."
    )


def method_text(n: int) -> str:
    """How the intervals were computed, for the report's header."""
    return (
        "The seed is the unit: one training per seed plays every target, so a seed's targets share one policy "
        "and are correlated, and resampling targets within seeds would build pseudo-seeds out of several "
        "policies and make intervals too narrow. Every cell is computed from one value per seed (its "
        "episode-weighted mean over the targets, the evaluation's own number): the mean over seeds, its 95 % "
        f"interval in brackets and the per-seed values in parentheses (min-max beyond {SPREAD_LIST_MAX} seeds). "
        f"Below {BOOTSTRAP_MIN_SEEDS} seeds the interval is Student-t with n - 1 degrees of freedom, of the "
        "per-seed values or of the paired per-seed differences; from "
        f"{BOOTSTRAP_MIN_SEEDS} seeds on, rliable's percentile bootstrap over whole seeds ({REPS} replications, "
        f"numpy seed {BOOTSTRAP_SEED}). This study: n = {n}, {interval_method(n)}. "
        f"From {IQM_MIN_SEEDS} seeds on the tables add rliable's IQM over seeds; P(JEDP-RL > X) is rliable's "
        "`probability_of_improvement` over seed pairs; both with whole-seed bootstrap CIs."
    )
