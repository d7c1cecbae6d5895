"""The paper's claims one by one, each set beside our numbers with a test, and JEDP-RL against every other
method of the study.

The paper's claims compare JEDP-RL with PPO-RL, as the paper does. ``PRIMARY`` names the paper's headline
claims, fixed here before any run: convergence speed, navigation steps and generalisation (Table II SR
pooled over its conditions, and vessel fine-tuned SR). Their verdicts are Holm-adjusted over that set
(``jedp.report.stats.primary_verdicts``); every other row is exploratory (interval and p-values only).
``comparisons`` sets JEDP-RL beside every other method and controller that ran, exploratory too.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from jedp.report import paper as pt
from jedp.report.stats import (
    ClaimTest,
    Scores,
    cell,
    exploratory,
    fmt_interval,
    primary_verdicts,
    probability_of_improvement,
)
from jedp.report.study_data import Getter, StudyData, label, table1, table2, vessel_finetuned, vessel_zero_shot

CONVERGENCE = "JEDP-RL converges faster than PPO-RL (training SR at plateau)"
NAVIGATION = "JEDP-RL needs fewer navigation steps after convergence (training, last 20 % of the steps)"
TABLE2_POOLED = "Table II pooled over its conditions: JEDP-RL SR > PPO-RL SR"
FINETUNED = "Vessel fine-tuned: JEDP-RL SR > PPO-RL SR"
#: The primary claims, fixed before any run: the paper's headline claims. Holm's family is this set.
PRIMARY = (CONVERGENCE, NAVIGATION, TABLE2_POOLED, FINETUNED)


class Claim(NamedTuple):
    claim: str
    paper: str
    ours: str
    tested: str
    """The per-seed difference the test uses, named, with its mean, 95 % interval and per-seed values."""
    verdict: str
    primary: bool = False
    p_for: float = float("nan")
    """One-sided sign-flip p in the paper's direction (NaN: not tested)."""
    p_against: float = float("nan")
    """The opposite one-sided p."""


class Comparison(NamedTuple):
    """JEDP-RL against one other method in one evaluation, on SR (higher is better) and AE (lower is)."""

    evaluation: str
    method: str
    sr_diff: str
    sr_poi: str
    sr_verdict: str
    ae_diff: str
    ae_poi: str
    ae_verdict: str


def _tested(name: str, diffs: Scores | list, digits: int = 1) -> str:
    return f"{name}: {cell(diffs, digits)}"


def _paired(a: list, b: list) -> Scores:
    """``a - b`` per seed (None gives NaN)."""
    return Scores.per_seed([np.nan if x is None or y is None else x - y for x, y in zip(a, b, strict=True)])


def _trajectory(data: StudyData) -> tuple[str, str]:
    """TL sampled per decision (the paper's numbers fit it); TL per substep for results that predate it."""
    if data.diff_scores(table1, "TL_decision").n == 0 and data.diff_scores(table1, "TL").n > 0:
        return "TL", "TL per substep, probes included: these results have no per-decision TL"
    return "TL_decision", "TL sampled per decision, as the paper's fits"


def _plateau_count(data: StudyData, m: str) -> str:
    runs = data.learning[m]
    return f"{sum(bool(lr and lr.at_plateau) for lr in runs)}/{len(runs)}"


def _convergence(data: StudyData, paper: dict) -> tuple[Claim, ClaimTest]:
    conv = data.conv
    counts = f"runs at plateau: PPO {_plateau_count(data, 'ppo')}, JEDP {_plateau_count(data, 'jedp')}"
    diffs = _paired(conv["ppo"], conv["jedp"])
    if data.at_plateau(("ppo", "jedp")):
        ours = f"PPO {cell(conv['ppo'], 0)} vs JEDP {cell(conv['jedp'], 0)} steps ({counts})"
        return Claim(CONVERGENCE, pt.convergence(paper), ours, _tested("PPO - JEDP steps", diffs, 0), ""), ClaimTest(
            diffs, +1
        )
    claim = Claim(CONVERGENCE, pt.convergence(paper), counts, "steps to plateau need every run at plateau", "")
    return claim, ClaimTest(None, +1, untested="runs not at plateau")


def claims(data: StudyData, paper: dict) -> list[Claim]:
    """Every claim of the paper the study can check, primary ones first verdicted together; none when
    PPO-RL or JEDP-RL is missing from the results."""
    if not {"ppo", "jedp"} <= set(data.methods):
        return []

    def sc(getter: Getter, m: str, k: str) -> Scores:
        return data.scores(getter, m, k)

    def vs(getter: Getter, k: str, digits: int = 1, unit: str = "%") -> str:
        return f"{cell(sc(getter, 'jedp', k), digits)} vs {cell(sc(getter, 'ppo', k), digits)} {unit}"

    rows: list[tuple[Claim, ClaimTest]] = [_convergence(data, paper)]
    ns = _paired(data.ns_after["jedp"], data.ns_after["ppo"])
    ours = f"{cell(data.ns_after['jedp'])} vs {cell(data.ns_after['ppo'])}"
    rows.append((Claim(NAVIGATION, pt.ns_after(paper), ours, _tested("JEDP - PPO", ns), ""), ClaimTest(ns, -1)))

    t1 = table1
    sr1 = data.diff_scores(t1, "SR")
    rows.append(
        (
            Claim(
                "Table I: JEDP-RL SR >= PPO-RL SR on unseen targets",
                pt.table1(paper, "SR", "%"),
                vs(t1, "SR"),
                _tested("JEDP - PPO", sr1),
                "",
            ),
            ClaimTest(sr1, +1),
        )
    )
    ae = data.diff_scores(t1, "AE_success")
    ae_ours = f"{vs(t1, 'AE_success', 2, 'mm')}; over all episodes {vs(t1, 'AE', 2, 'mm')}"
    rows.append(
        (
            Claim(
                "Table I: JEDP-RL has lower average error (successful episodes, as the paper's AE)",
                pt.table1(paper, "AE", "mm", ".2f"),
                ae_ours,
                _tested("JEDP - PPO (successful episodes)", ae, 2),
                "",
            ),
            ClaimTest(ae, -1),
        )
    )
    key, how = _trajectory(data)
    tl = data.diff_scores(t1, key)
    rows.append(
        (
            Claim(
                f"Table I: JEDP-RL's trajectory is slightly longer ({how})",
                pt.table1(paper, "TL", "mm", change=True),
                vs(t1, key, unit="mm"),
                _tested("JEDP - PPO", tl),
                "",
            ),
            ClaimTest(tl, +1),
        )
    )
    known = [c for c in data.conditions if c in paper["table2"]]  # a condition not of the paper: nothing to check
    for cond in known:
        g = table2(cond)
        d = data.diff_scores(g, "SR")
        rows.append(
            (
                Claim(
                    f"Table II {cond}: JEDP-RL SR > PPO-RL SR",
                    pt.table2_sr(paper, cond),
                    vs(g, "SR"),
                    _tested("JEDP - PPO", d),
                    "",
                ),
                ClaimTest(d, +1),
            )
        )
    if known:
        pooled = {m: data.pooled_table2(m, "SR") for m in ("jedp", "ppo")}
        d = pooled["jedp"] - pooled["ppo"]
        paper_pooled = {m: np.mean([paper["table2"][c][m]["SR"] for c in known]) for m in ("jedp", "ppo")}
        rows.append(
            (
                Claim(
                    TABLE2_POOLED,
                    f"{paper_pooled['jedp']:.1f} vs {paper_pooled['ppo']:.1f} % (mean of its {len(known)} conditions)",
                    f"{cell(pooled['jedp'])} vs {cell(pooled['ppo'])} %",
                    _tested("JEDP - PPO (per seed, mean over conditions)", d),
                    "",
                ),
                ClaimTest(d, +1),
            )
        )
    zs, ft = data.diff_scores(vessel_zero_shot, "SR"), data.diff_scores(vessel_finetuned, "SR")
    rows += [
        (
            Claim(
                "Vessel zero-shot: JEDP-RL SR > PPO-RL SR",
                pt.zero_shot_gap(paper),
                vs(vessel_zero_shot, "SR"),
                _tested("JEDP - PPO", zs),
                "",
            ),
            ClaimTest(zs, +1),
        ),
        (
            Claim(FINETUNED, pt.finetuned_sr(paper), vs(vessel_finetuned, "SR"), _tested("JEDP - PPO", ft), ""),
            ClaimTest(ft, +1),
        ),
    ]
    best_len = data.best_len
    length = _paired(best_len["ppo"], best_len["jedp"])
    rows.append(
        (
            Claim(
                "Fine-tuning: PPO-RL's best average episode length is longer than JEDP-RL's",
                pt.best_length(paper),
                f"{cell(best_len['ppo'])} vs {cell(best_len['jedp'])} steps",
                _tested("PPO - JEDP", length),
                "",
            ),
            ClaimTest(length, +1),
        )
    )
    up = {m: data.branch_sr(m, "finetuned", "upper") for m in ("ppo", "jedp")}
    lo = {m: data.branch_sr(m, "finetuned", "lower") for m in ("ppo", "jedp")}
    imbalance = {m: [abs(u - w) for u, w in zip(up[m], lo[m], strict=True)] for m in ("ppo", "jedp")}
    balance = _paired(imbalance["jedp"], imbalance["ppo"])
    rows.append(
        (
            Claim(
                "Vessel fine-tuned: JEDP-RL is more balanced across branches (|SR_up - SR_low| smaller)",
                pt.branches(paper),
                f"PPO {cell(up['ppo'])}/{cell(lo['ppo'])} %, JEDP {cell(up['jedp'])}/{cell(lo['jedp'])} %",
                _tested("JEDP - PPO imbalance", balance),
                "",
            ),
            ClaimTest(balance, -1),
        )
    )
    primary = [(c, t) for c, t in rows if c.claim in PRIMARY]
    verdicts = dict(zip((c.claim for c, _ in primary), primary_verdicts([t for _, t in primary]), strict=True))
    out = []
    for c, t in rows:
        c = c._replace(p_for=t.p(t.direction), p_against=t.p(-t.direction))
        if c.claim in verdicts:
            out.append(c._replace(verdict=verdicts[c.claim], primary=True))
        else:
            out.append(c._replace(verdict=exploratory(t.diffs, t.direction)))
    return sorted(out, key=lambda c: not c.primary)


def comparisons(data: StudyData, reference: str = "jedp") -> list[Comparison]:
    """``reference`` (JEDP-RL) against every other method and controller in every evaluation; none without it.

    Per evaluation and method or controller X (a controller runs every seed's evaluation sequence, so it
    pairs by seed too; it has no fine-tuned evaluation): the per-seed difference reference - X on SR and AE
    (all episodes: the fair comparison between methods of different SR) with its interval, rliable's
    P(reference better than X) over seed pairs with its CI, and exploratory one-sided p-values.
    """
    if reference not in data.methods:
        return []
    out = []
    for name, g in data.evaluations():
        for m in data.rows_of(name):
            if m == reference:
                continue
            row = [name, label(m)]
            for k, direction, digits in (("SR", +1, 1), ("AE", -1, 2)):
                diff = data.diff_scores(g, k, reference, m)
                x, y = data.scores(g, reference, k), data.scores(g, m, k)
                poi = probability_of_improvement(Scores(direction * x.values), Scores(direction * y.values))
                row += [cell(diff, digits), fmt_interval(poi, 2), exploratory(diff, direction)]
            out.append(Comparison(*row))
    return out
