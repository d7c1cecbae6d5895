"""``report.md``: claims, tables beside the paper's values, figures, videos and where each number comes from."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np

from jedp.report import paper as pt
from jedp.report.claims import PRIMARY, Comparison
from jedp.report.claims import comparisons as make_comparisons
from jedp.report.stats import (
    ALPHA,
    IQM_MIN_SEEDS,
    NAN,
    Scores,
    cell,
    fmt_interval,
    interval,
    iqm,
    method_text,
    min_p,
    rule_text,
    seeds_needed,
)
from jedp.report.study_data import Getter, StudyData, label, table1, table2, vessel_finetuned, vessel_zero_shot
from jedp.runs.learning import PLATEAU_DRIFT, PLATEAU_RANGE, THRESHOLDS, Learning
from jedp.runs.machine import machine_line, tally_text

METRICS = ("SR", "AE", "NS", "TL")


def md_cell(text: str) -> str:
    """Escape pipes in a table cell: the branch-balance claim's "|SR_up - SR_low|" would split the row."""
    return text.replace("|", "\\|")


def _paper_row(p: dict | None) -> str:
    return f"{p['SR']:g} / {p['AE']:g} / {p['NS']:g} / {p['TL']:g}" if p else "n/a"


def _with_iqm(data: StudyData) -> bool:
    """IQM columns only where there are seeds enough to trim (``IQM_MIN_SEEDS``)."""
    return data.n_seeds >= IQM_MIN_SEEDS


def _iqm(data: StudyData, getter: Getter, m: str, k: str, digits: int) -> str:
    return fmt_interval(iqm(data.scores(getter, m, k)), digits)


def _mean(values: Scores, digits: int = 1) -> str:
    """The mean over seeds alone, for a share or a count shown beside a cell that has its interval."""
    return fmt_interval((float(np.mean(values.finite)) if values.n else float("nan"), NAN, NAN), digits)


def metrics_table(data: StudyData, getter: Getter, paper_rows: dict, ym: float) -> list[str]:
    """Markdown rows of SR/AE/NS/TL per method and controller for one evaluation, beside the paper's values."""
    with_iqm = _with_iqm(data)
    lines = [
        "| Policy | YM | SR [%] | AE [mm] all episodes | AE [mm] successful | NS | TL per decision [mm] | "
        "TL per substep [mm]; probes' part (mean) | "
        "distinct episodes of all (mean) | "
        + ("IQM SR [%] / AE [mm] | " if with_iqm else "")
        + "paper SR / AE / NS / TL |",
        "|---|---|---|---|---|---|---|---|---|" + ("---|" if with_iqm else "") + "---|",
    ]
    for m in data.evaluated:
        keys = (*METRICS, "AE_success", "TL_probe", "TL_decision", "distinct", "episodes")
        v = {k: data.scores(getter, m, k) for k in keys}
        iqm_cell = f"{_iqm(data, getter, m, 'SR', 1)} / {_iqm(data, getter, m, 'AE', 2)} | " if with_iqm else ""
        lines.append(
            f"| {label(m)} | {ym:g} | {cell(v['SR'])} | {cell(v['AE'], 2)} | {cell(v['AE_success'], 2)} | "
            f"{cell(v['NS'])} | "
            f"{cell(v['TL_decision'])} | {cell(v['TL'])}; probes {_mean(v['TL_probe'])} | "
            f"{cell(v['distinct'], 0)} of {_mean(v['episodes'], 0)} | {iqm_cell}{_paper_row(paper_rows.get(m))} |"
        )
    return lines


def _steps(step: int | None, budget: int) -> str:
    return f"> {budget:,}" if step is None else f"{step:,}"


def _censored_mean(runs: list[Learning | None], threshold: float) -> str:
    """Mean steps to ``threshold`` over seeds; a censored run counts at its budget and makes it a lower bound."""
    known = [lr for lr in runs if lr is not None]
    if not known:
        return "n/a"
    steps = [lr.reached[threshold] if lr.reached[threshold] is not None else lr.budget for lr in known]
    censored = sum(lr.reached[threshold] is None for lr in known)
    mean = sum(steps) / len(steps)
    return f"{mean:,.0f}" if not censored else f">= {mean:,.0f} (lower bound: {censored} of {len(known)} censored)"


def learning_table(data: StudyData) -> list[str]:
    """Per run: at plateau or not (with the numbers the rule reads), the first step at each SR threshold
    (censored at the budget) and the convergence step; per method, the mean steps to each threshold."""
    th = " | ".join(f"steps to SR {t:g}" for t in THRESHOLDS)
    lines = [
        f"| Policy | seed | at plateau | smoothed SR at end / at 80 % / range of last 20 % | {th} | converged at |",
        "|---|---|---|---|" + "---|" * len(THRESHOLDS) + "---|",
    ]
    for m in data.methods:
        for s, lr in zip(data.seeds, data.learning[m], strict=True):
            if lr is None:
                lines.append(
                    f"| {label(m)} | {s['seed']} | n/a (no episode log kept) | |" + " |" * len(THRESHOLDS) + " |"
                )
                continue
            reached = " | ".join(_steps(lr.reached[t], lr.budget) for t in THRESHOLDS)
            conv = _steps(lr.converged_at, lr.budget) if lr.at_plateau else "not at plateau"
            lines.append(
                f"| {label(m)} | {s['seed']} | {'yes' if lr.at_plateau else 'no'} | "
                f"{lr.end:.2f} / {lr.at_80:.2f} / {lr.tail_range:.2f} | {reached} | {conv} |"
            )
        means = " | ".join(_censored_mean(data.learning[m], t) for t in THRESHOLDS)
        lines.append(f"| {label(m)} | mean | | | {means} | |")
    return lines


def _training(data: StudyData, paper: dict) -> str:
    """The training paragraph: the plateau rule, and the paper's numbers where its two methods both ran."""
    text = (
        "Training SR is each episode's success flag smoothed with a trailing mean over 10 % of the run's "
        "episodes (at least 20). A run is **at plateau** when its smoothed SR at the end differs by less than "
        f"{PLATEAU_DRIFT:g} from its value at 80 % of the steps and varies by less than {PLATEAU_RANGE:g} "
        "(max - min) over the last 20 % of the steps, so a collapse is not a plateau. A threshold a run never "
        'reaches is censored at its budget ("> budget"); a mean that includes one is a lower bound. A run at '
        f"plateau converged at the first step its smoothed SR came within {PLATEAU_DRIFT:g} of its plateau level "
        "(the mean over the last 20 % of the steps). The convergence claim is tested only when every run of "
        "both methods is at plateau. NS after convergence: the mean length of the successful training episodes "
        f"in the last 20 % of the steps: {', '.join(f'{label(m)} {cell(data.ns_after[m])}' for m in data.methods)}"
    )
    if {"ppo", "jedp"} <= set(data.methods):
        text += f" (paper {pt.ns_after_note(paper)}; steps to converge, paper {pt.convergence_note(paper)})"
    return text + "."


def comparison_table(rows: list[Comparison]) -> list[str]:
    """JEDP-RL against every other method, one row per evaluation and method."""
    return [
        "| evaluation | JEDP-RL vs | SR: JEDP-RL - X [%] | P(JEDP-RL > X) on SR | p (SR higher) | "
        "AE: JEDP-RL - X [mm] | P(JEDP-RL < X) on AE | p (AE lower) |",
        "|---|---|---|---|---|---|---|---|",
        *[
            "| "
            + " | ".join(md_cell(x) for x in r[:4])
            + f" | **{md_cell(r[4])}** | "
            + " | ".join(md_cell(x) for x in r[5:7])
            + f" | **{md_cell(r[7])}** |"
            for r in rows
        ],
    ]


def _comparisons(data: StudyData, rows: list[Comparison]) -> list[str]:
    if "jedp" not in data.methods:
        return ["JEDP-RL is not in this study: no comparison with the other methods.", ""]
    if not rows:
        return ["JEDP-RL is the only method in this study: nothing to compare it with.", ""]
    others = ", ".join(label(m) for m in data.evaluated if m != "jedp")
    return [
        "### JEDP-RL against every other method in the study",
        "",
        f"Every evaluation, JEDP-RL against each other method and controller ({others}). The difference is "
        "JEDP-RL minus the other, per seed (a controller runs every seed's evaluation sequence), with its "
        "95 % CI; P(JEDP-RL > X) is rliable's probability of improvement (on AE: "
        "that JEDP-RL's error is lower, AE over all episodes) with its whole-seed bootstrap 95 % CI; every row is "
        "exploratory: the one-sided sign-flip p-values in JEDP-RL's favour (for) and against.",
        "",
        *comparison_table(rows),
        "",
    ]


def key_findings(data: StudyData, claims: list) -> list[str]:
    """Three lines for the top of the report, generated from the verdicts and the Table I means."""
    lines = ["> **Key findings**", ">"]
    primary = [c for c in claims if c.primary]
    if primary:
        counts = Counter(c.verdict.split(" (", 1)[0] for c in primary)
        need = seeds_needed(len(primary))
        reach = (
            f"{data.n_seeds} seeds cannot support any (the smallest p is 1/{2**data.n_seeds}; {need} seeds are needed)"
            if min_p(data.n_seeds) > ALPHA / len(primary)
            else f"{data.n_seeds} seeds can support one where they agree"
        )
        summary = ", ".join(f"{n} {w}" for w, n in counts.most_common())
        lines.append(f"> 1. The paper's {len(primary)} primary claims (Holm-adjusted): {summary}; {reach}.")
    sr = {m: interval(data.scores(table1, m, "SR"))[0] for m in data.evaluated}
    ranked = sorted(data.evaluated, key=lambda m: -np.nan_to_num(sr[m], nan=-1.0))
    table1_sr = ", ".join(f"{label(m)} {sr[m]:.1f} %" for m in ranked)
    lines.append(f"> 2. Table I SR, mean over seeds: {table1_sr}.")
    agree = [c.claim for c in claims if c.p_for <= min_p(data.n_seeds)]
    disagree = [c.claim for c in claims if c.p_against <= min_p(data.n_seeds)]
    if data.n_seeds < 2:
        lines.append("> 3. One seed: no difference can be told from chance.")
    else:
        lines.append(
            f"> 3. Every seed agrees with the paper on: {'; '.join(agree) or 'nothing'}. "
            f"Every seed goes against it on: {'; '.join(disagree) or 'nothing'} (exploratory unless primary)."
        )
    return lines


def markdown(
    out: Path,
    data: StudyData,
    paper: dict,
    claims: list,
    videos: list[str],
    info: dict,
    comparisons: list[Comparison] | None = None,
) -> list[str]:
    """The report's lines. ``info`` is the study's (``jedp.study.study_info``): settings, envs, conditions.

    ``comparisons``: JEDP-RL against every other method (``jedp.report.claims.comparisons``), computed here
    where not given.
    """
    conditions = info["conditions"]
    if comparisons is None:
        comparisons = make_comparisons(data)
    steps = info["budget_steps"]
    md = [
        "# JEDP-RL study report",
        "",
        *key_findings(data, claims),
        "",
        f"Generated by `{info['command']}` — budget **{info['budget']}** "
        f"({steps['train_steps']:,} training steps per method, "
        f"{steps['finetune_steps']:,} fine-tuning steps, "
        f"{steps['eval_steps']:,}-step evaluation sequences), {info['seeds']} seed(s), "
        f"on {info['machine']}; wall time {info['wall_s_total'] / 60:.1f} min.",
        "",
        f"Evaluations made on: {tally_text(info['machines']) if 'machines' in info else machine_line(None) + '.'} "
        "Bit-identical only on the same CPU (model and SIMD extensions) with the same MuJoCo, numpy and torch "
        "(README, Reproducibility).",
        "",
        *([info["revised"], ""] if info.get("revised") else []),
        *([info["rerendered"], ""] if info.get("rerendered") else []),
        method_text(data.n_seeds),
        "",
        "Paper values from `jedp/data/paper_values.json` (source table/figure given there). "
        "Numbers at the `smoke` budget are meaningless; they only exercise the pipeline.",
        "",
        "## Claims, one by one",
        "",
        rule_text(len(PRIMARY), data.n_seeds),
        "",
        "| claim | primary | paper | ours | difference tested [95 % CI] (per seed) | verdict |",
        "|---|---|---|---|---|---|",
        *[
            f"| {md_cell(c.claim)} | {'*primary*' if c.primary else 'exploratory'} | {md_cell(c.paper)} | "
            f"{md_cell(c.ours)} | {md_cell(c.tested)} | **{md_cell(c.verdict)}** |"
            for c in claims
        ],
        "",
        *_comparisons(data, comparisons),
        f"## Training ({info['train_env']}, E = {conditions['table1']['young_modulus']:g}, targetlist_A)",
        "",
        "![training curves](fig3a_training_curves.png)",
        "",
        _training(data, paper),
        "",
        *learning_table(data),
        "",
        "![NS after convergence](fig3b_navigation_steps.png)",
        "",
        f"## Table I — {conditions['table1']['title']}",
        "",
        *metrics_table(data, table1, paper["table1"], conditions["table1"]["young_modulus"]),
        "",
        "## Table II — generalization",
        "",
    ]
    for c in conditions["table2"]:
        table = metrics_table(data, table2(c["key"]), paper["table2"].get(c["key"], {}), c["young_modulus"])
        md += [f"**{c['title']}**", "", *table, ""]
    md += [
        f"## Vessel — zero-shot and fine-tuned ({info['transfer_env']}, targetlist_B)",
        "",
        "| Policy | zero-shot SR [%] | fine-tuned SR [%] | SR upper / lower (fine-tuned) | upper:lower ratio | "
        "best avg episode length |" + (" IQM SR zero-shot / fine-tuned [%] |" if _with_iqm(data) else ""),
        "|---|---|---|---|---|---|" + ("---|" if _with_iqm(data) else ""),
    ]
    for m in data.methods:
        up, lo = data.branch_sr(m, "finetuned", "upper"), data.branch_sr(m, "finetuned", "lower")
        ratios = [u / lw if lw else float("nan") for u, lw in zip(up, lo, strict=True)]
        zs, ft = data.scores(vessel_zero_shot, m, "SR"), data.scores(vessel_finetuned, m, "SR")
        iqm_cell = (
            f" {_iqm(data, vessel_zero_shot, m, 'SR', 1)} / {_iqm(data, vessel_finetuned, m, 'SR', 1)} |"
            if _with_iqm(data)
            else ""
        )
        md.append(
            f"| {label(m)} | {cell(zs)} | {cell(ft)} | "
            f"{cell(up)} / {cell(lo)} | {cell(ratios, 2)} | {cell(data.best_len[m])} |{iqm_cell}"
        )
    for m in data.controllers:  # zero-shot only: a controller is not trained, so not fine-tuned either
        zs = data.scores(vessel_zero_shot, m, "SR")
        up, lo = data.branch_sr(m, "zero_shot", "upper"), data.branch_sr(m, "zero_shot", "lower")
        iqm_cell = f" {_iqm(data, vessel_zero_shot, m, 'SR', 1)} / n/a |" if _with_iqm(data) else ""
        branches = f"upper {cell(up)} / lower {cell(lo)}"
        md.append(f"| {label(m)} | {cell(zs)} ({branches}) | n/a | n/a | n/a | n/a |{iqm_cell}")
    md += [
        "",
        pt.vessel_note(paper),
        "",
        "![vessel](fig5_vessel.png)",
        "",
        "## Videos",
        "",
        *[f"- [{v}]({v})" if v.endswith(".gif") else f"- {v}" for v in videos],
        "",
        "## Where every number comes from",
        "",
        "| stage | run folder (config.yaml + command.txt inside) |",
        "|---|---|",
    ]
    for s in data.seeds:
        for k, r in s["runs"].items():
            md.append(f"| seed {s['seed']} {k} | `{Path(r).relative_to(out) if Path(r).is_relative_to(out) else r}` |")
    md += [
        "",
        "Evaluation JSONs (config and code version inside) are under `evals/`; `state.json` maps stages to "
        "their outputs.",
        "",
    ]
    return md
