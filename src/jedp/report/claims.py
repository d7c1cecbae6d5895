"""The paper's claims one by one, each set beside our numbers with a verdict.

The claims compare JEDP-RL with PPO-RL, as the paper does; other methods in a study appear in the tables
and figures but not here.
"""

from __future__ import annotations

from jedp.report import paper as pt
from jedp.report.stats import cell, verdict
from jedp.report.study_data import StudyData, table1, table2, vessel_finetuned, vessel_zero_shot

Claim = tuple[str, str, str, str]
"""(claim, the paper's numbers, ours, verdict)."""


def claims(data: StudyData, paper: dict) -> list[Claim]:
    """Every claim the study can check; none when PPO-RL or JEDP-RL is missing from the results."""
    if not {"ppo", "jedp"} <= set(data.methods):
        return []
    conv, ns_after, best_len, t1 = data.conv, data.ns_after, data.best_len, table1
    out = [
        (
            "JEDP-RL converges faster than PPO-RL",
            pt.convergence(paper),
            f"ratio PPO/JEDP {cell(data.ratio, 2)} (PPO {cell(conv['ppo'], 0)}, JEDP {cell(conv['jedp'], 0)} steps)",
            verdict([r - 1 for r in data.ratio], +1),
        ),
        (
            "JEDP-RL needs fewer navigation steps after convergence",
            pt.ns_after(paper),
            f"{cell(ns_after['jedp'])} vs {cell(ns_after['ppo'])}",
            verdict([j - p for j, p in zip(ns_after["jedp"], ns_after["ppo"], strict=True)], -1),
        ),
        (
            "Table I: JEDP-RL SR >= PPO-RL SR on unseen targets",
            pt.table1(paper, "SR", "%"),
            f"{cell(data.metric(t1, 'jedp', 'SR'))} vs {cell(data.metric(t1, 'ppo', 'SR'))} %",
            verdict(data.diffs(t1, "SR"), +1),
        ),
        (
            "Table I: JEDP-RL has lower average error",
            pt.table1(paper, "AE", "mm", ".2f"),
            f"{cell(data.metric(t1, 'jedp', 'AE'), 2)} vs {cell(data.metric(t1, 'ppo', 'AE'), 2)} mm",
            verdict(data.diffs(t1, "AE"), -1),
        ),
        (
            "Table I: JEDP-RL's trajectory is slightly longer (TL sampled per decision, as the paper's fits)",
            pt.table1(paper, "TL", "mm", change=True),
            f"{cell(data.metric(t1, 'jedp', 'TL_decision'))} vs {cell(data.metric(t1, 'ppo', 'TL_decision'))} mm",
            verdict(data.diffs(t1, "TL_decision"), +1),
        ),
    ]
    for cond in data.conditions:
        if cond not in paper["table2"]:
            continue  # not a condition of the paper: nothing to check it against
        g = table2(cond)
        out.append(
            (
                f"Table II {cond}: JEDP-RL SR > PPO-RL SR",
                pt.table2_sr(paper, cond),
                f"{cell(data.metric(g, 'jedp', 'SR'))} vs {cell(data.metric(g, 'ppo', 'SR'))} %",
                verdict(data.diffs(g, "SR"), +1),
            )
        )
    vz, vf = vessel_zero_shot, vessel_finetuned
    out += [
        (
            "Vessel zero-shot: JEDP-RL SR > PPO-RL SR",
            pt.zero_shot_gap(paper),
            f"{cell(data.metric(vz, 'jedp', 'SR'))} vs {cell(data.metric(vz, 'ppo', 'SR'))} %",
            verdict(data.diffs(vz, "SR"), +1),
        ),
        (
            "Vessel fine-tuned: JEDP-RL SR > PPO-RL SR",
            pt.finetuned_sr(paper),
            f"{cell(data.metric(vf, 'jedp', 'SR'))} vs {cell(data.metric(vf, 'ppo', 'SR'))} %",
            verdict(data.diffs(vf, "SR"), +1),
        ),
        (
            "Fine-tuning: PPO-RL's best average episode length is longer than JEDP-RL's",
            pt.best_length(paper),
            f"{cell(best_len['ppo'])} vs {cell(best_len['jedp'])} steps",
            verdict([p - j for p, j in zip(best_len["ppo"], best_len["jedp"], strict=True)], +1),
        ),
    ]
    up = {m: data.branch_sr(m, "finetuned", "upper") for m in ("ppo", "jedp")}
    lo = {m: data.branch_sr(m, "finetuned", "lower") for m in ("ppo", "jedp")}
    imbalance = {m: [abs(u - w) for u, w in zip(up[m], lo[m], strict=True)] for m in ("ppo", "jedp")}
    out.append(
        (
            "Vessel fine-tuned: JEDP-RL is more balanced across branches (|SR_up - SR_low| smaller)",
            pt.branches(paper),
            f"PPO {cell(up['ppo'])}/{cell(lo['ppo'])} %, JEDP {cell(up['jedp'])}/{cell(lo['jedp'])} %",
            verdict([j - p for j, p in zip(imbalance["jedp"], imbalance["ppo"], strict=True)], -1),
        )
    )
    return out
