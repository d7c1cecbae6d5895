"""The report's statistics with the seed as the unit: t-intervals and whole-seed bootstraps, the exact
sign-flip test, Holm over the primary claims, IQM and probability of improvement over seeds, the plateau
and threshold rule, and re-rendering a stored study folder. Small constructed numbers; no training."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from rliable import library as rly
from rliable import metrics as rlm
from scipy import stats as sps

from jedp.report import stats
from jedp.report.stats import ClaimTest, Scores
from jedp.report.study_data import StudyData, table1
from jedp.runs.learning import learning

NAN = float("nan")
REPO = Path(__file__).resolve().parents[1]


# ---------------------------------------------------------------------------------------------- intervals
def _t_interval(x) -> tuple[float, float]:
    x = np.asarray(x, float)
    return sps.t.interval(0.95, len(x) - 1, loc=x.mean(), scale=sps.sem(x))


def _correlated_study(per_seed: list[float], n_targets: int = 10) -> StudyData:
    """Every target of seed s scores ``per_seed[s]``: a seed's targets are perfectly correlated."""
    seeds = []
    for x in per_seed:
        per_target = {str(t): {"episodes": 4, "SR": x} for t in range(n_targets)}
        seeds.append({"table1": {"jedp": {"episodes": 4 * n_targets, "SR": x, "per_target": per_target}}})
    return StudyData(seeds, {}, {}, {}, {}, {}, {}, {})


def test_correlated_targets_give_the_t_interval_of_the_seeds_wider_than_a_within_target_bootstrap():
    per_seed = [88.2, 84.3, 61.2, 25.3, 69.6]  # PPO-RL's Table I SR in docs/study_v1
    data = _correlated_study(per_seed)
    mean, lo, hi = stats.interval(data.scores(table1, "jedp", "SR"))
    assert mean == pytest.approx(np.mean(per_seed))
    assert (lo, hi) == pytest.approx(_t_interval(per_seed), rel=1e-12)
    assert (round(lo), round(hi)) == (35, 97)  # the "t-interval about [35, 97]"
    # What the old report did: rliable's stratified bootstrap, seeds resampled within each target.
    matrix = np.repeat(np.array(per_seed)[:, None], 10, axis=1)
    with stats.fixed_seed():
        _, ci = rly.get_interval_estimates({"x": matrix}, lambda x: np.array([rlm.aggregate_mean(x)]), reps=1000)
    b_lo, b_hi = ci["x"][:, 0]
    assert lo < b_lo and b_hi < hi
    assert (hi - lo) > 1.5 * (b_hi - b_lo)


def test_differences_are_paired_by_seed():
    a, b = Scores.per_seed([5.0, 7.0, 9.0, NAN]), Scores.per_seed([4.0, 5.0, 6.0, 1.0])
    d = a - b
    assert d.n == 3 and list(d.finite) == [1.0, 2.0, 3.0]
    assert stats.interval(d)[1:] == pytest.approx(_t_interval([1.0, 2.0, 3.0]))
    assert stats.interval(a - a) == (0.0, 0.0, 0.0)


def test_ten_seeds_or_more_use_rliables_whole_seed_bootstrap():
    x = np.random.default_rng(3).normal(50.0, 10.0, 12)
    mean, lo, hi = stats.interval(x)
    with stats.fixed_seed():
        _, ci = rly.get_interval_estimates(
            {"x": x[:, None]}, lambda s: np.array([s.mean()]), reps=stats.REPS, method="percentile"
        )
    assert (lo, hi) == pytest.approx(tuple(ci["x"][:, 0]), rel=1e-12)
    assert lo < mean < hi
    assert stats.interval_method(12) == "whole-seed bootstrap" and stats.interval_method(9) == "Student-t"


def test_intervals_are_deterministic_and_leave_the_callers_rng_alone():
    x = np.random.default_rng(4).normal(size=11)
    np.random.seed(123)
    expected = np.random.random()
    np.random.seed(123)
    first = stats.interval(x)
    assert np.random.random() == expected
    assert stats.interval(x) == first


def test_one_seed_gives_its_value_without_interval_or_spread():
    mean, lo, hi = stats.interval([3.25])
    assert mean == 3.25 and np.isnan(lo) and np.isnan(hi)
    assert stats.cell([3.25], 2) == "3.25"
    assert stats.cell([NAN]) == "n/a" and stats.cell([]) == "n/a"


def test_cells_show_the_per_seed_values_or_their_range():
    lo, hi = _t_interval([1.0, 2.0, 3.0])
    assert stats.cell([1.0, 2.0, 3.0]) == f"2.0 [{lo:.1f}, {hi:.1f}] (1.0 / 2.0 / 3.0)"
    assert stats.cell([1.0, NAN, 3.0]).endswith("(1.0 / n/a / 3.0)")
    assert stats.cell([1.0, 2.0, 3.0, 4.0, 5.0, 9.0]).endswith("(min-max 1.0-9.0)")


def test_iqm_is_rliables_over_seeds():
    x = np.array([1.0, 5.0, 6.0, 7.0, 40.0])
    point, lo, hi = stats.iqm(x)
    assert point == pytest.approx(rlm.aggregate_iqm(x[:, None])) and point == pytest.approx(6.0)
    assert lo <= point <= hi


# ---------------------------------------------------------------------------------------------- P(X > Y)
def test_probability_of_improvement_over_seeds():
    y = np.random.default_rng(0).random(5)
    assert stats.probability_of_improvement(y + 1.0, y) == (1.0, 1.0, 1.0)
    assert stats.probability_of_improvement(y, y + 1.0) == (0.0, 0.0, 0.0)
    assert stats.probability_of_improvement(y[:1] + 1.0, y[:1])[0] == 1.0  # one seed: no CI
    p, lo, hi = stats.probability_of_improvement(y, y.copy())
    assert p == 0.5 and lo <= 0.5 <= hi
    assert stats.probability_of_improvement(np.full(3, 7.0), np.full(3, 7.0)) == (0.5, 0.5, 0.5)


@pytest.mark.parametrize("shape", [(1, 1), (3, 1), (5, 1), (2, 3)])
def test_vectorised_probability_matches_rliable(shape):
    """The bootstrap's fast statistic is rliable's ``probability_of_improvement``, ties included."""
    rng = np.random.default_rng(sum(shape))
    x, y = rng.integers(0, 4, shape).astype(float), rng.integers(0, 4, (shape[0] + 1, shape[1])).astype(float)
    assert stats._poi_pairs(x, y)[0] == pytest.approx(rlm.probability_of_improvement(x, y), abs=1e-12)
    assert stats._poi_pairs(x, x)[0] == pytest.approx(rlm.probability_of_improvement(x, x), abs=1e-12)


# ---------------------------------------------------------------------------------------------- curves
def test_band_is_the_pointwise_t_interval_below_ten_seeds():
    curves = np.random.default_rng(0).normal(0.0, 1.0, (4, 30)).cumsum(axis=1)
    mean, lo, hi = stats.band(curves)
    assert mean == pytest.approx(curves.mean(axis=0))
    assert (lo[7], hi[7]) == pytest.approx(_t_interval(curves[:, 7]))
    assert np.all(lo <= mean + 1e-12) and np.all(mean <= hi + 1e-12) and np.any(hi - lo > 0)
    assert stats.band(curves[:1])[1:] == (None, None)


# ---------------------------------------------------------------------------------------------- tests
def test_sign_flip_test_against_hand_computed_cases():
    assert stats.sign_flip_p([4.0, 5.0, 6.0, 5.0, 4.0], +1) == 1 / 32  # all positive: only the observed signs
    assert stats.sign_flip_p([4.0, 5.0, 6.0, 5.0, 4.0], -1) == 1.0
    # d = (1, 2, -0.5), sum 2.5: of the 8 sign patterns' sums (2.5, 3.5, -1.5, -0.5, 0.5, 1.5, -3.5, -2.5)
    # two are >= 2.5 and seven are <= 2.5.
    assert stats.sign_flip_p([1.0, 2.0, -0.5], +1) == 2 / 8
    assert stats.sign_flip_p([1.0, 2.0, -0.5], -1) == 7 / 8
    assert stats.sign_flip_p([1.0, 2.0, -0.5, NAN], +1) == 2 / 8  # a seed without a value is dropped
    assert np.isnan(stats.sign_flip_p([], +1))
    # The Table II SR "supported" verdict of the original v1 report: five differences of one sign.
    assert stats.sign_flip_p([14.3, 14.5, 8.7, 52.4, 1.2], +1) == 1 / 32
    assert stats.min_p(5) == 1 / 32


def test_holm_on_known_p_values():
    assert stats.holm([0.01, 0.04, 0.03, 0.005]) == pytest.approx([0.03, 0.06, 0.06, 0.02])
    assert stats.holm([0.5, NAN]) == pytest.approx([1.0, 1.0])  # an untested claim counts as p = 1
    assert stats.holm([0.001]) == [0.001]


def test_the_cannot_reach_significance_message():
    assert stats.seeds_needed(4) == 7
    text = stats.significance_text(5, 4)
    assert text.startswith("n = 5: the smallest one-sided p is 1/32 = 0.03125; Holm over 4 primary claims needs 0.0125")
    assert "no primary claim can be supported with 5 seeds; 7 seeds are the fewest that can (1/128" in text
    assert "can be supported when the seeds agree" in stats.significance_text(7, 4)


def test_primary_verdicts_are_holm_adjusted_over_the_family():
    agree7, agree5 = Scores.per_seed([1.0] * 7), Scores.per_seed([1.0] * 5)
    weak = Scores.per_seed([1.0, -1.0, 2.0, -2.0, 0.5, 0.1, -0.3])
    family = [
        ClaimTest(agree7, +1),
        ClaimTest(weak, +1),
        ClaimTest(Scores(-agree7.values), +1),
        ClaimTest(None, +1, "x"),
    ]
    v = stats.primary_verdicts(family)
    assert v[0] == "supported (Holm p = 0.0312)"  # 4 x 1/128
    assert v[1].startswith("inconclusive (Holm p = ")
    assert v[2] == "contradicted (Holm p = 0.0312)"
    assert v[3] == "not tested (x)"
    # The same agreement with 5 seeds cannot pass Holm's first step (4 x 1/32 = 0.125).
    assert stats.primary_verdicts([ClaimTest(agree5, +1)] * 4)[0] == "inconclusive (Holm p = 0.125 for, 1 against)"
    assert stats.primary_verdicts([ClaimTest(Scores.per_seed([0.0] * 5), +1)]) == [
        "inconclusive (tie: every difference 0)"
    ]
    assert stats.primary_verdicts([ClaimTest(Scores.per_seed([NAN]), +1)]) == ["no data"]


def test_exploratory_rows_get_both_p_values_and_no_verdict():
    assert stats.exploratory([4.0, 5.0, 6.0, 5.0, 4.0], +1) == "exploratory (p = 0.0312 for, 1 against)"
    assert stats.exploratory([4.0, 5.0, 6.0, 5.0, 4.0], -1) == "exploratory (p = 1 for, 0.0312 against)"
    assert stats.exploratory([0.0, 0.0], +1) == "exploratory (tie: every difference 0)"
    assert stats.exploratory([NAN, None], +1) == "no data"


def test_rule_text_states_the_rule_and_the_seed_count():
    text = stats.rule_text(4, 5)
    assert "sign-flip" in text and "Holm" in text and "exploratory" in text
    assert stats.significance_text(5, 4) in text


# ---------------------------------------------------------------------------------------------- plateau
def _episodes(curve: np.ndarray, steps_per_episode: int = 100) -> tuple[np.ndarray, np.ndarray]:
    """Deterministic success flags whose running count follows the integral of ``curve`` (a flag is 1
    where the integral passes a whole number), so their trailing mean follows the curve."""
    flags = np.diff(np.floor(np.concatenate([[0.0], np.cumsum(curve)]) + 1e-9))
    return steps_per_episode * (np.arange(len(curve)) + 1), flags


def test_a_rising_run_is_not_at_plateau_and_reaches_its_thresholds_in_order():
    steps, flags = _episodes(np.linspace(0.0, 1.0, 400))
    lr = learning(steps, flags)
    assert not lr.at_plateau and lr.converged_at is None
    r = lr.reached
    assert r[0.5] < r[0.8] < r[0.9] <= steps[-1]
    assert abs(r[0.5] - 0.5 * steps[-1]) < 0.12 * steps[-1]  # the smoothed curve lags by about half a window


def test_a_plateau_converges_where_it_reaches_its_level():
    curve = np.concatenate([np.linspace(0.0, 0.9, 150), np.full(350, 0.9)])
    steps, flags = _episodes(curve)
    lr = learning(steps, flags)
    assert lr.at_plateau and lr.plateau == pytest.approx(0.9, abs=0.03)
    assert lr.reached[0.5] < lr.converged_at < 20_000  # the rise ends at episode 150 (step 15,000)
    assert lr.reached[0.8] is not None


def test_a_collapse_inside_the_last_fifth_is_not_a_plateau():
    curve = np.full(500, 0.9)
    curve[405:435] = 0.1  # collapses in the last 20 % and recovers: end and 80 % agree, the range does not
    steps, flags = _episodes(curve)
    lr = learning(steps, flags)
    assert abs(lr.end - lr.at_80) < 0.05 and lr.tail_range >= 0.10
    assert not lr.at_plateau


def test_a_threshold_never_reached_is_censored():
    steps, flags = _episodes(np.full(300, 0.4))
    lr = learning(steps, flags)
    assert lr.at_plateau  # flat at 0.4: a plateau, however low
    assert lr.reached == {0.5: None, 0.8: None, 0.9: None}
    assert lr.budget == steps[-1]
    assert learning([], []) is None


# ---------------------------------------------------------------------------------------------- re-rendering
def test_rerender_keeps_a_stored_studys_numbers(tmp_path):
    """The v0 quick report has no run folders: its training figures stay the original render's, its cells
    come from the stored results, AE over successful episodes from the evals' episodes, and nothing it only
    reads is touched."""
    from jedp.report import rerender

    folder = tmp_path / "v0"
    shutil.copytree(REPO / "docs" / "quick_report_v0", folder)
    before = {p.name: p.read_bytes() for p in folder.iterdir() if p.is_file() and p.suffix in (".json", ".png")}
    md = rerender(folder).read_text()
    assert {p.name: p.read_bytes() for p in folder.iterdir() if p.name in before} == before
    assert "| PPO-RL | 15000 | 100.0 | 2.46 | 2.46 | 25.6 |" in md and "| JEDP-RL | 10000 | 100.0 | 2.16 | 2.16 |" in md
    assert "| PPO-RL | 0 | n/a (no episode log kept) |" in md
    assert "The seed is the unit" in md and "figures are the original render's" in md and "**Revised.**" in md
    stored = json.loads((folder / "results.json").read_text())
    assert not any("AE_success" in m for m in stored["seeds"][0]["table1"].values())
    claims = [
        line for line in md.splitlines() if line.startswith("| ") and ("*primary*" in line or "| exploratory |" in line)
    ]
    assert len(claims) == 13
    assert sum("*primary*" in line for line in claims) == 4
    assert "**not tested (runs not at plateau)**" in md
    # v0's evaluations predate TL per decision: the trajectory claim falls back to TL per substep.
    assert "no per-decision TL) | exploratory | 21.39 vs 19.55 mm (+9.4 %) | 117.6 vs 38.4 mm |" in md
