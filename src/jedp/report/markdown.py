"""``report.md``: claims, tables beside the paper's values, figures, videos and where each number comes from."""

from __future__ import annotations

from pathlib import Path

from jedp.report import paper as pt
from jedp.report.claims import Comparison
from jedp.report.claims import comparisons as make_comparisons
from jedp.report.stats import IQM_MIN_SEEDS, cell, fmt_interval, iqm, method_text, rule_text
from jedp.report.study_data import Getter, StudyData, label, table1, table2, vessel_finetuned, vessel_zero_shot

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
    return fmt_interval(iqm(data.target_scores(getter, m, k)), digits)


def metrics_table(data: StudyData, getter: Getter, paper_rows: dict, ym: float) -> list[str]:
    """Markdown rows of SR/AE/NS/TL per method and controller for one evaluation, beside the paper's values."""
    with_iqm = _with_iqm(data)
    lines = [
        "| Policy | YM | SR [%] | AE [mm] | NS | TL per decision [mm] | TL per substep [mm] (probes) | "
        "distinct episodes | " + ("IQM SR [%] / AE [mm] | " if with_iqm else "") + "paper SR / AE / NS / TL |",
        "|---|---|---|---|---|---|---|---|" + ("---|" if with_iqm else "") + "---|",
    ]
    for m in data.evaluated:
        keys = (*METRICS, "TL_probe", "TL_decision", "distinct", "episodes")
        v = {k: data.scores(getter, m, k) for k in keys}
        iqm_cell = f"{_iqm(data, getter, m, 'SR', 1)} / {_iqm(data, getter, m, 'AE', 2)} | " if with_iqm else ""
        lines.append(
            f"| {label(m)} | {ym:g} | {cell(v['SR'])} | {cell(v['AE'], 2)} | {cell(v['NS'])} | "
            f"{cell(v['TL_decision'])} | {cell(v['TL'])} ({cell(v['TL_probe'])}) | "
            f"{cell(v['distinct'], 0)} of {cell(v['episodes'], 0)} | {iqm_cell}{_paper_row(paper_rows.get(m))} |"
        )
    return lines


def _by_method(values: dict[str, list], methods, digits: int = 1) -> str:
    """ "PPO-RL 1800, JEDP-RL 2000": one cell per method."""
    return ", ".join(f"{label(m)} {cell(values[m], digits)}" for m in methods)


def _training(data: StudyData, paper: dict) -> str:
    """The training paragraph; the paper's numbers where the paper's two methods both ran."""
    both = {"ppo", "jedp"} <= set(data.methods)
    conv = f"Steps to convergence (definition in `jedp.runs.convergence`): {_by_method(data.conv, data.methods, 0)}"
    if both:
        conv += f"; ratio {cell(data.ratio, 2)} (paper {pt.convergence_note(paper)})"
    ns = f"NS after convergence: {_by_method(data.ns_after, data.methods)}"
    if both:
        ns += f" (paper {pt.ns_after_note(paper)})"
    return f"{conv}. {ns}."


def _steps(c: float | None) -> str:
    return "not converged" if c is None or c != c else f"{c:,.0f}"


def convergence_table(data: StudyData) -> list[str]:
    """Steps to convergence per seed, their mean with its CI, and NS after convergence, per method."""
    lines = [
        "| Policy | steps to convergence, per seed | mean [95 % CI] | NS after convergence [95 % CI] |",
        "|---|---|---|---|",
    ]
    for m in data.methods:
        per_seed = ", ".join(_steps(c) for c in data.conv[m])
        lines.append(f"| {label(m)} | {per_seed} | {cell(data.conv[m], 0)} | {cell(data.ns_after[m])} |")
    return lines


def comparison_table(rows: list[Comparison]) -> list[str]:
    """JEDP-RL against every other method, one row per evaluation and method."""
    return [
        "| evaluation | JEDP-RL vs | SR: JEDP-RL - X [%] | P(JEDP-RL > X) on SR | verdict (SR higher) | "
        "AE: JEDP-RL - X [mm] | P(JEDP-RL < X) on AE | verdict (AE lower) |",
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
        "that JEDP-RL's error is lower) with its 95 % CI; the verdict follows the rule above.",
        "",
        *comparison_table(rows),
        "",
    ]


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
        f"Generated by `{info['command']}` — budget **{info['budget']}** "
        f"({steps['train_steps']:,} training steps per method, "
        f"{steps['finetune_steps']:,} fine-tuning steps, "
        f"{steps['eval_steps']:,}-step evaluation sequences), {info['seeds']} seed(s), "
        f"on {info['machine']}; wall time {info['wall_s_total'] / 60:.1f} min.",
        "",
        *([info["rerendered"], ""] if info.get("rerendered") else []),
        method_text(data.stratified),
        "",
        "Paper values from `jedp/data/paper_values.json` (source table/figure given there). "
        "Numbers at the `smoke` budget are meaningless; they only exercise the pipeline.",
        "",
        "## Claims, one by one",
        "",
        rule_text(),
        "",
        "| claim | paper | ours | difference tested [95 % CI] | verdict |",
        "|---|---|---|---|---|",
        *[
            f"| {md_cell(c)} | {md_cell(p)} | {md_cell(o)} | {md_cell(t)} | **{md_cell(v)}** |"
            for c, p, o, t, v in claims
        ],
        "",
        *_comparisons(data, comparisons),
        f"## Training ({info['train_env']}, E = {conditions['table1']['young_modulus']:g}, targetlist_A)",
        "",
        "![training curves](fig3a_training_curves.png)",
        "",
        _training(data, paper),
        "",
        *convergence_table(data),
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
