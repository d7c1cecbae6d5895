"""The paper's claims one by one, each set beside our numbers with a verdict, and JEDP-RL against every
other method of the study.

The paper's claims compare JEDP-RL with PPO-RL, as the paper does. ``comparisons`` sets JEDP-RL beside
every other method and controller that ran (PPO-RL, any baseline), evaluation by evaluation, under the same
verdict rule (``jedp.report.stats.verdict``).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from jedp.report import paper as pt
from jedp.report.stats import Scores, cell, fmt_interval, probability_of_improvement, verdict
from jedp.report.study_data import Getter, StudyData, label, table1, table2, vessel_finetuned, vessel_zero_shot


class Claim(NamedTuple):
    claim: str
    paper: str
    ours: str
    tested: str
    """The per-seed difference the verdict tests, named, with its mean and 95 % CI."""
    verdict: str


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


def _paired(a: list, b: list) -> list[float]:
    """``a - b`` per seed (None, e.g. a run that never converged, gives NaN)."""
    return [np.nan if x is None or y is None else x - y for x, y in zip(a, b, strict=True)]


def _trajectory_claim(data: StudyData, paper: dict) -> Claim:
    """TL sampled per decision (the paper's numbers fit it); TL per substep for results that predate it."""
    key, how = "TL_decision", "TL sampled per decision, as the paper's fits"
    if data.diff_scores(table1, key).n == 0 and data.diff_scores(table1, "TL").n > 0:
        key, how = "TL", "TL per substep, probes included: these results have no per-decision TL"
    sj, sp = data.scores(table1, "jedp", key), data.scores(table1, "ppo", key)
    return Claim(
        f"Table I: JEDP-RL's trajectory is slightly longer ({how})",
        pt.table1(paper, "TL", "mm", change=True),
        f"{cell(sj)} vs {cell(sp)} mm",
        _tested("JEDP - PPO", sj - sp),
        verdict(sj - sp, +1),
    )


def claims(data: StudyData, paper: dict) -> list[Claim]:
    """Every claim of the paper the study can check; none when PPO-RL or JEDP-RL is missing from the results."""
    if not {"ppo", "jedp"} <= set(data.methods):
        return []
    conv, ns_after, best_len, t1 = data.conv, data.ns_after, data.best_len, table1

    def sc(getter: Getter, m: str, k: str) -> Scores:
        return data.scores(getter, m, k)

    ns_diff = _paired(ns_after["jedp"], ns_after["ppo"])
    out = [
        Claim(
            "JEDP-RL converges faster than PPO-RL",
            pt.convergence(paper),
            f"ratio PPO/JEDP {cell(data.ratio, 2)} (PPO {cell(conv['ppo'], 0)}, JEDP {cell(conv['jedp'], 0)} steps)",
            _tested("ratio - 1", [r - 1 for r in data.ratio], 2),
            verdict([r - 1 for r in data.ratio], +1),
        ),
        Claim(
            "JEDP-RL needs fewer navigation steps after convergence",
            pt.ns_after(paper),
            f"{cell(ns_after['jedp'])} vs {cell(ns_after['ppo'])}",
            _tested("JEDP - PPO", ns_diff),
            verdict(ns_diff, -1),
        ),
        Claim(
            "Table I: JEDP-RL SR >= PPO-RL SR on unseen targets",
            pt.table1(paper, "SR", "%"),
            f"{cell(sc(t1, 'jedp', 'SR'))} vs {cell(sc(t1, 'ppo', 'SR'))} %",
            _tested("JEDP - PPO", data.diff_scores(t1, "SR")),
            verdict(data.diff_scores(t1, "SR"), +1),
        ),
        Claim(
            "Table I: JEDP-RL has lower average error",
            pt.table1(paper, "AE", "mm", ".2f"),
            f"{cell(sc(t1, 'jedp', 'AE'), 2)} vs {cell(sc(t1, 'ppo', 'AE'), 2)} mm",
            _tested("JEDP - PPO", data.diff_scores(t1, "AE"), 2),
            verdict(data.diff_scores(t1, "AE"), -1),
        ),
        _trajectory_claim(data, paper),
    ]
    for cond in data.conditions:
        if cond not in paper["table2"]:
            continue  # not a condition of the paper: nothing to check it against
        g = table2(cond)
        out.append(
            Claim(
                f"Table II {cond}: JEDP-RL SR > PPO-RL SR",
                pt.table2_sr(paper, cond),
                f"{cell(sc(g, 'jedp', 'SR'))} vs {cell(sc(g, 'ppo', 'SR'))} %",
                _tested("JEDP - PPO", data.diff_scores(g, "SR")),
                verdict(data.diff_scores(g, "SR"), +1),
            )
        )
    vz, vf = vessel_zero_shot, vessel_finetuned
    len_diff = _paired(best_len["ppo"], best_len["jedp"])
    out += [
        Claim(
            "Vessel zero-shot: JEDP-RL SR > PPO-RL SR",
            pt.zero_shot_gap(paper),
            f"{cell(sc(vz, 'jedp', 'SR'))} vs {cell(sc(vz, 'ppo', 'SR'))} %",
            _tested("JEDP - PPO", data.diff_scores(vz, "SR")),
            verdict(data.diff_scores(vz, "SR"), +1),
        ),
        Claim(
            "Vessel fine-tuned: JEDP-RL SR > PPO-RL SR",
            pt.finetuned_sr(paper),
            f"{cell(sc(vf, 'jedp', 'SR'))} vs {cell(sc(vf, 'ppo', 'SR'))} %",
            _tested("JEDP - PPO", data.diff_scores(vf, "SR")),
            verdict(data.diff_scores(vf, "SR"), +1),
        ),
        Claim(
            "Fine-tuning: PPO-RL's best average episode length is longer than JEDP-RL's",
            pt.best_length(paper),
            f"{cell(best_len['ppo'])} vs {cell(best_len['jedp'])} steps",
            _tested("PPO - JEDP", len_diff),
            verdict(len_diff, +1),
        ),
    ]
    up = {m: data.branch_sr(m, "finetuned", "upper") for m in ("ppo", "jedp")}
    lo = {m: data.branch_sr(m, "finetuned", "lower") for m in ("ppo", "jedp")}
    imbalance = {m: [abs(u - w) for u, w in zip(up[m], lo[m], strict=True)] for m in ("ppo", "jedp")}
    balance_diff = _paired(imbalance["jedp"], imbalance["ppo"])
    out.append(
        Claim(
            "Vessel fine-tuned: JEDP-RL is more balanced across branches (|SR_up - SR_low| smaller)",
            pt.branches(paper),
            f"PPO {cell(up['ppo'])}/{cell(lo['ppo'])} %, JEDP {cell(up['jedp'])}/{cell(lo['jedp'])} %",
            _tested("JEDP - PPO imbalance", balance_diff),
            verdict(balance_diff, -1),
        )
    )
    return out


def comparisons(data: StudyData, reference: str = "jedp") -> list[Comparison]:
    """``reference`` (JEDP-RL) against every other method and controller in every evaluation; none without it.

    Per evaluation and method or controller X (a controller runs every seed's evaluation sequence, so it
    pairs by seed too; it has no fine-tuned evaluation): the per-seed difference reference - X on SR and AE
    with its CI (paired by seed, stratified by target where the results allow), rliable's P(reference better
    than X) over seeds and targets with its CI, and the verdict under the claims' rule (SR higher, AE lower is better).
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
                x, y = data.target_scores(g, reference, k), data.target_scores(g, m, k)
                poi = probability_of_improvement(direction * x, direction * y)
                row += [cell(diff, digits), fmt_interval(poi, 2), verdict(diff, direction)]
            out.append(Comparison(*row))
    return out
