"""The study report's rendering: HTML from the Markdown, figure axes and annotations, claim verdicts.

Built from a small fake study (episode CSVs and evaluation numbers written here), so no training runs.
"""

from __future__ import annotations

import csv
import re
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pytest
from scipy import stats as sps

from jedp.report import claims as cl
from jedp.report import html_page, stats
from jedp.report import markdown as mdown
from jedp.report import paper as pt
from jedp.report import study_figures as figs
from jedp.report.paper import paper_values
from jedp.report.study_data import StudyData
from jedp.runs import EPISODE_FIELDS
from jedp.study import TABLE1, TABLE2, TRAIN_ENV, TRANSFER_ENV

NAN = float("nan")
METHODS = ("ppo", "jedp")  # the paper's two methods, whose claims the report checks


def _write_run(folder: Path, n: int = 40, success: float = 0.0, offset: float = 0.0) -> str:
    """A run folder holding only ``episodes.csv``: a rising reward (``offset`` added) and a constant success flag."""
    folder.mkdir(parents=True)
    with (folder / "episodes.csv").open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=EPISODE_FIELDS)
        w.writeheader()
        for i in range(n):
            w.writerow(
                {
                    "step": 100 * (i + 1),
                    "episode": i + 1,
                    "reward": -50.0 + i + offset,
                    "length": 100,
                    "success": success,
                    "path_mm": 10.0,
                    "probe_path_mm": 12.0,
                    "distance_mm": 5.0,
                    "wall_s": 0.1 * i,
                }
            )
    return str(folder)


def _metrics(sr_value: float) -> dict:
    return {"SR": sr_value, "AE": 3.0, "NS": 100.0, "TL": 20.0, "TL_probe": 22.0}


def _study_data(tmp_path: Path, methods=METHODS) -> StudyData:
    """One seed of a smoke-sized study: 0 % SR everywhere, no convergence, NS after convergence n/a."""
    runs = {k: _write_run(tmp_path / k) for m in methods for k in (m, f"vessel_{m}")}
    branch = {"upper": {"SR": 0.0}, "lower": {"SR": 0.0}, "ratio": NAN}
    seed = {
        "seed": 0,
        "runs": runs,
        "table1": {m: _metrics(0.0) for m in methods},
        "table2": {c: {m: _metrics(0.0) for m in methods} for c in paper_values()["table2"] if c != "source"},
        "vessel": {
            m: {"zero_shot": _metrics(0.0), "finetuned": _metrics(0.0), "finetuned_branch": branch} for m in methods
        },
    }
    return StudyData(
        seeds=[seed],
        runs={m: [runs[m]] for m in methods},
        vessel_runs={m: [runs[f"vessel_{m}"]] for m in methods},
        learning={m: [None] for m in methods},
        ns_after={m: [NAN] for m in methods},
        best_len={m: [100.0] for m in methods},
        zero_shot={m: [0.0] for m in methods},
        finetuned={m: [0.0] for m in methods},
    )


def _target_metrics(successes: list[int], episodes: int = 4) -> dict:
    """An evaluation's metrics with its per-target ones: ``successes[t]`` of ``episodes`` hit target t."""
    per_target = {
        str(t): {"episodes": episodes, "SR": 100.0 * k / episodes, "AE": 5.0 - k, "NS": 50.0 if k else NAN}
        for t, k in enumerate(successes)
    }
    n = episodes * len(successes)
    overall = {
        "episodes": n,
        "SR": 100.0 * sum(successes) / n,
        "AE": sum((5.0 - k) * episodes for k in successes) / n,
        "NS": 50.0 if sum(successes) else NAN,
        "TL": 20.0,
        "TL_probe": 0.0,
    }
    return {**overall, "per_target": per_target}


def _seeded_study(tmp_path: Path, methods: tuple[str, ...], n_seeds: int, successes: dict[str, list]) -> StudyData:
    """``n_seeds`` seeds; method m hits ``successes[m][t]`` of 4 episodes at target t in every evaluation
    (``successes[m][seed][t]`` where it is given per seed)."""
    return StudyData.from_results(_seeded_results(tmp_path, methods, n_seeds, successes))


def _seeded_results(tmp_path: Path, methods: tuple[str, ...], n_seeds: int, successes: dict[str, list]) -> dict:
    """``jedp.study.collect_results``-shaped results of ``_seeded_study``."""
    seeds = []
    for s in range(n_seeds):
        hits = {m: h[s] if isinstance(h[0], list) else h for m, h in successes.items()}
        runs = {
            k: _write_run(tmp_path / f"{k}_{s}", success=1.0, offset=3.0 * s)
            for m in methods
            for k in (m, f"vessel_{m}")
        }
        ev = {m: _target_metrics(hits[m]) for m in methods}
        branch = {"upper": {"SR": 50.0}, "lower": {"SR": 50.0}}
        seeds.append(
            {
                "seed": s,
                "runs": runs,
                "table1": ev,
                "table2": {c.key: ev for c in TABLE2},
                "vessel": {m: {"zero_shot": ev[m], "finetuned": ev[m], "finetuned_branch": branch} for m in methods},
            }
        )
    return {"seeds": seeds}


@pytest.fixture
def data(tmp_path) -> StudyData:
    return _study_data(tmp_path)


@pytest.fixture
def info() -> dict:
    """The study info the report reads (``jedp.study.study_info``'s keys)."""
    return {
        "command": "jedp reproduce --budget smoke",
        "budget": "smoke",
        "budget_steps": {"train_steps": 1000, "finetune_steps": 500, "eval_steps": 300},
        "seeds": 1,
        "methods": list(METHODS),
        "train_env": TRAIN_ENV,
        "transfer_env": TRANSFER_ENV,
        "conditions": {"table1": TABLE1.to_dict(), "table2": [c.to_dict() for c in TABLE2]},
        "machine": "test",
        "wall_s_total": 60.0,
    }


# ---------------------------------------------------------------------------------------------- HTML
SAMPLE_MD = [
    "# Report",
    "",
    "Some **bold** text and a `code span`.",
    "",
    "| claim | verdict |",
    "|---|---|",
    "| a | **supported** |",
    "",
    "![training curves](fig.png)",
    "",
    "- [video.gif](video.gif)",
]


def test_html_renders_markdown(tmp_path):
    html_page.write_html(tmp_path, SAMPLE_MD)
    page = (tmp_path / "report.html").read_text()
    assert "<h1>Report</h1>" in page
    assert "<th>claim</th>" in page
    assert "<strong>bold</strong>" in page and "<strong>supported</strong>" in page
    assert "<code>code span</code>" in page
    assert '<a href="video.gif">video.gif</a>' in page
    assert '<img src="fig.png" alt="training curves"' in page
    assert "**" not in page and "`" not in page
    assert "<style>" in page


def test_full_report_html_keeps_table_rows_whole(tmp_path, data, info):
    """The branch-balance claim has "|SR_up - SR_low|" in its text: it must not split the claims row."""
    paper = paper_values()
    claims = cl.claims(data, paper)
    md = mdown.markdown(tmp_path, data, paper, claims, ["video_stomach_ppo.gif"], info)
    html_page.write_html(tmp_path, md)
    page = (tmp_path / "report.html").read_text()
    rows = re.findall(r"<tr>(.*?)</tr>", page, flags=re.S)
    balance = [r for r in rows if "more balanced across branches" in r]
    assert len(balance) == 1
    assert balance[0].count("<td>") == 6
    assert "(|SR_up - SR_low| smaller)" in balance[0]
    assert '<a href="video_stomach_ppo.gif">' in page
    assert "**" not in page


# ---------------------------------------------------------------------------------------------- figures
def test_success_rate_axis_starts_at_zero(data):
    fig, ax = plt.subplots()
    figs.plot_curves(ax, data.runs, "success", "success rate (smoothed)", rate=True)
    lo, hi = ax.get_ylim()
    plt.close(fig)
    assert lo >= 0
    assert hi >= 1


def test_fig3a_success_panel_starts_at_zero(data):
    fig = figs.fig3a(data)
    lo, hi = fig.axes[0].get_ylim()
    plt.close(fig)
    assert lo >= 0 and hi >= 1


def test_fig5c_sr_bars_start_at_zero(data):
    fig = figs.fig5(data)
    lo, hi = fig.axes[2].get_ylim()
    plt.close(fig)
    assert lo >= 0 and hi >= 100


def test_fig3b_says_na_for_missing_values(data):
    fig = figs.fig3b(data, paper_values())
    texts = [t.get_text() for t in fig.axes[0].texts]
    plt.close(fig)
    assert texts.count("n/a") == 2


def test_fig3b_writes_our_values(data):
    data.ns_after = {"ppo": [31.0], "jedp": [NAN]}
    fig = figs.fig3b(data, paper_values())
    texts = [t.get_text() for t in fig.axes[0].texts]
    plt.close(fig)
    assert "31.0" in texts and "n/a" in texts


def test_write_figures_saves_all(tmp_path, data):
    figs.write_figures(tmp_path, data, paper_values())
    for name in ("fig3a_training_curves.png", "fig3b_navigation_steps.png", "fig5_vessel.png"):
        assert (tmp_path / name).stat().st_size > 0


# ---------------------------------------------------------------------------------------------- verdicts
def test_table1_sr_tie_is_not_supported(data):
    """0 % vs 0 % SR in Table I used to read "supported" (the call site added 1e-9 to every difference)."""
    claims = {c.claim: c.verdict for c in cl.claims(data, paper_values())}
    v = claims["Table I: JEDP-RL SR >= PPO-RL SR on unseen targets"]
    assert v == "exploratory (tie: every difference 0)"
    assert claims[cl.TABLE2_POOLED] == claims[cl.FINETUNED] == "inconclusive (tie: every difference 0)"
    # Every number in this fake study is tied or missing, so no claim may read as supported.
    assert all(not v.startswith("supported") for v in claims.values())


def test_one_seed_report_names_its_primary_claims_and_what_one_seed_can_show(tmp_path, data, info):
    """With one seed: the primary claims come first and are marked, the untested convergence claim says why,
    and the report says that no primary claim can reach significance and how many seeds it would take."""
    paper = paper_values()
    claims = cl.claims(data, paper)
    assert [c.claim for c in claims if c.primary] == list(cl.PRIMARY)
    assert [c.primary for c in claims] == sorted((c.primary for c in claims), reverse=True)
    verdicts = {c.claim: c.verdict for c in claims}
    assert verdicts[cl.CONVERGENCE] == "not tested (runs not at plateau)"
    assert verdicts[cl.NAVIGATION] == "no data"  # no successful episode in this fake study
    assert all(c.verdict.startswith(("exploratory", "no data")) for c in claims if not c.primary)
    md = "\n".join(mdown.markdown(tmp_path, data, paper, claims, [], info))
    assert stats.rule_text(len(cl.PRIMARY), 1) in md
    assert "no primary claim can be supported with 1 seed; 7 seeds are the fewest that can" in md
    assert "Holm" in md and "not supported" not in md


PPO_HITS = [[1, 2, 0, 3], [0, 2, 1, 3], [1, 1, 0, 2], [2, 2, 0, 3], [1, 3, 0, 3], [1, 2, 1, 2], [0, 1, 1, 3]]
JEDP_HITS = [[3, 4, 2, 4], [4, 3, 2, 4], [3, 4, 3, 4], [2, 4, 2, 4], [3, 3, 2, 4], [3, 4, 3, 3], [4, 4, 1, 4]]


def _ci_of(text: str) -> tuple[float, float]:
    lo, hi = re.search(r"\[(-?[\d.]+), (-?[\d.]+)\]", text).groups()
    return float(lo), float(hi)


def test_seven_agreeing_seeds_support_the_primary_claims_and_five_cannot(tmp_path):
    """JEDP-RL hits more targets than PPO-RL on every seed. With 5 seeds the primary claims stay inconclusive
    (Holm: 4 x 1/32 = 0.125) while the exploratory rows get p = 1/32; with 7 they are supported (4 x 1/128)."""
    data = _seeded_study(tmp_path, METHODS, 5, {"ppo": PPO_HITS[:5], "jedp": JEDP_HITS[:5]})
    claims = {c.claim: c for c in cl.claims(data, paper_values())}
    sr = claims["Table I: JEDP-RL SR >= PPO-RL SR on unseen targets"]
    assert sr.verdict == "exploratory (p = 0.0312 for, 1 against)" and not sr.primary
    assert sr.tested.startswith("JEDP - PPO: 42.5 [")  # per seed (13 - 6, 13 - 6, 14 - 4, 12 - 7, 12 - 7) / 16
    lo, hi = _ci_of(sr.tested)
    d = [43.75, 43.75, 62.5, 31.25, 31.25]
    assert (lo, hi) == pytest.approx(
        tuple(round(x, 1) for x in sps.t.interval(0.95, 4, loc=np.mean(d), scale=sps.sem(d))), abs=0.051
    )
    assert sr.tested.endswith("(43.8 / 43.8 / 62.5 / 31.2 / 31.2)")
    assert claims[cl.TABLE2_POOLED].verdict == "inconclusive (Holm p = 0.125 for, 1 against)"
    assert claims[cl.FINETUNED].verdict == "inconclusive (Holm p = 0.125 for, 1 against)"
    seven = _seeded_study(tmp_path / "seven", METHODS, 7, {"ppo": PPO_HITS, "jedp": JEDP_HITS})
    v = {c.claim: c.verdict for c in cl.claims(seven, paper_values())}
    assert v[cl.TABLE2_POOLED] == v[cl.FINETUNED] == "supported (Holm p = 0.0312)"
    # Every fake run succeeds in every episode: all at plateau from the first, tested, and tied.
    assert v[cl.CONVERGENCE] == "inconclusive (tie: every difference 0)"
    # PPO-RL better: the same claims are contradicted.
    flipped = _seeded_study(tmp_path / "flip", METHODS, 7, {"jedp": PPO_HITS, "ppo": JEDP_HITS})
    v = {c.claim: c.verdict for c in cl.claims(flipped, paper_values())}
    assert v[cl.TABLE2_POOLED] == v[cl.FINETUNED] == "contradicted (Holm p = 0.0312)"
    assert v["Table I: JEDP-RL SR >= PPO-RL SR on unseen targets"] == "exploratory (p = 1 for, 0.00781 against)"


# ---------------------------------------------------------------------------------------------- paper values
# ---------------------------------------------------------------------------------------------- paper values
def test_paper_table2_keys_are_the_study_conditions():
    paper = paper_values()
    assert [k for k in paper["table2"] if k != "source"] == [c.key for c in TABLE2]
    for c in TABLE2:
        assert {paper["table2"][c.key][m]["YM"] for m in METHODS} == {c.young_modulus}
    assert {paper["table1"][m]["YM"] for m in METHODS} == {TABLE1.young_modulus}
    assert "arXiv:2509.00329" in paper["source"] and ".tex" not in paper["source"]


def test_paper_text_is_formatted_from_the_json():
    """The paper's numbers read as they did when they were literals in the report code."""
    paper = paper_values()
    assert pt.convergence(paper) == "3.2x (0.36M vs 1.12M steps)"
    assert pt.convergence_note(paper) == "1.12M / 0.36M = 3.2"
    assert pt.ns_after(paper) == "26 vs 32.5 (-25 %)"
    assert pt.ns_after_note(paper) == "32.5 / 26"
    assert pt.table1(paper, "SR", "%") == "100 vs 99 %"
    assert pt.table1(paper, "AE", "mm", ".2f") == "1.83 vs 2.20 mm"
    assert pt.table1(paper, "TL", "mm", change=True) == "21.39 vs 19.55 mm (+9.4 %)"
    assert pt.zero_shot_gap(paper) == "+11 points"
    assert pt.finetuned_sr(paper) == "83 vs 50 %"
    assert pt.best_length(paper) == "+19 %"
    assert pt.branches(paper) == "PPO 82/7 %, JEDP 82/69 %"
    assert pt.vessel_note(paper) == (
        "Paper: zero-shot JEDP-RL +11 points over PPO-RL; fine-tuned SR 83 % vs 50 %; "
        "branches PPO-RL 82/7 % (9.8:1), JEDP-RL 82/69 % (1.2:1); best episode length PPO-RL +19 %."
    )


def test_claims_and_markdown_follow_the_paper_values(tmp_path, data, info):
    """Change a paper number in the JSON and the report changes with it: no copy of it is left in the code."""
    paper = paper_values()
    paper["vessel"]["finetuned_sr"]["jedp"] = 77.0
    paper["convergence_steps"]["ratio"] = 9.9
    paper["ns_after_convergence"]["ppo"] = 52.0
    claims = {c.claim: c.paper for c in cl.claims(data, paper)}
    assert claims["Vessel fine-tuned: JEDP-RL SR > PPO-RL SR"] == "77 vs 50 %"
    assert claims[cl.CONVERGENCE].startswith("9.9x")
    assert claims[cl.NAVIGATION] == "26 vs 52 (-100 %)"
    md = "\n".join(mdown.markdown(tmp_path, data, paper, list(cl.claims(data, paper)), [], info))
    assert "fine-tuned SR 77 % vs 50 %" in md and "= 9.9)" in md and "(paper 52 / 26;" in md


# ---------------------------------------------------------------------------------------------- methods
def test_report_renders_whatever_methods_ran(tmp_path, info):
    """Tables and figures loop over the methods in the results; the paper's claims need both of its methods."""
    data = _study_data(tmp_path, methods=("jedp",))
    paper = paper_values()
    assert cl.claims(data, paper) == []
    md = mdown.markdown(tmp_path, data, paper, [], [], info)
    rows = [line for line in md if line.startswith("| JEDP-RL |")]
    assert len(rows) == 2 + 1 + len(TABLE2) + 1  # learning (the seed and the mean), Table I, Table II, vessel
    assert not any(line.startswith("| PPO-RL |") for line in md)
    assert "JEDP-RL is the only method in this study: nothing to compare it with." in md
    figs.write_figures(tmp_path, data, paper)
    fig = figs.fig3b(data, paper)
    assert [t.get_text() for t in fig.axes[0].get_xticklabels()] == ["JEDP-RL"]
    plt.close(fig)


def test_legends_come_from_the_method_registry(data):
    from jedp.methods import METHODS as REGISTRY

    fig, ax = plt.subplots()
    figs.plot_curves(ax, data.runs, "reward", "episode reward")
    lines = {line.get_label(): line.get_color() for line in ax.get_lines()}
    plt.close(fig)
    assert lines == {REGISTRY[m].label: REGISTRY[m].color for m in METHODS}


def test_report_does_not_import_the_study():
    """Imports run downward: the report reads results; only the CLI runs the study (jedp.study)."""
    import subprocess
    import sys

    code = (
        "import sys, jedp.report.study_report; "
        "bad = [m for m in sys.modules if m.startswith('jedp.study') or m == 'jedp.train.runner']; "
        "assert not bad, bad"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr


THREE = ("ppo", "jedp", "framestack-ppo")


def test_three_methods_get_a_row_each_and_jedp_is_compared_with_both(tmp_path, info):
    """``--methods ppo jedp framestack-ppo``: every table has a row per method, and the claims section sets
    JEDP-RL beside each other method in every evaluation."""
    hits = {"ppo": [1, 2, 0, 3], "jedp": [3, 4, 2, 4], "framestack-ppo": [0, 1, 0, 1]}
    data = _seeded_study(tmp_path, THREE, 5, hits)
    paper = paper_values()
    md = mdown.markdown(tmp_path, data, paper, cl.claims(data, paper), [], {**info, "methods": list(THREE)})
    for label in ("PPO-RL", "JEDP-RL", "FrameStack-PPO"):
        assert sum(line.startswith(f"| {label} |") for line in md) == (5 + 1) + 1 + len(TABLE2) + 1
    comparisons = cl.comparisons(data)
    assert len(comparisons) == 2 * (1 + len(TABLE2) + 2)
    assert {c.method for c in comparisons} == {"PPO-RL", "FrameStack-PPO"}
    vs_fs = [c for c in comparisons if c.method == "FrameStack-PPO"]
    agree = "exploratory (p = 0.0312 for, 1 against)"  # JEDP-RL better on all 5 seeds
    assert {c.sr_verdict for c in vs_fs} == {agree} and {c.ae_verdict for c in vs_fs} == {agree}
    assert {c.sr_poi for c in vs_fs} == {"1.00 [1.00, 1.00]"} and {c.ae_poi for c in vs_fs} == {"1.00 [1.00, 1.00]"}
    assert "### JEDP-RL against every other method in the study" in md
    row = "| Table I | FrameStack-PPO | 68.8 [68.8, 68.8] (68.8 / 68.8 / 68.8 / 68.8 / 68.8) | 1.00 [1.00, 1.00] |"
    assert any(line.startswith(row) for line in md)
    assert any(line.startswith("| vessel fine-tuned | PPO-RL |") for line in md)
    # 5 seeds: the tables carry rliable's IQM; the paper's claims (JEDP-RL vs PPO-RL) are still there.
    assert any("IQM SR [%] / AE [mm]" in line for line in md)
    assert any(line.startswith("| Table I: JEDP-RL SR >= PPO-RL SR") for line in md)
    fig = figs.fig3b(data, paper)
    assert [t.get_text() for t in fig.axes[0].get_xticklabels()] == ["PPO-RL", "JEDP-RL", "FrameStack-PPO"]
    plt.close(fig)


def test_several_seeds_draw_ci_bands_in_the_registrys_colours(tmp_path):
    from matplotlib.colors import to_rgba

    from jedp.methods import METHODS as REGISTRY

    data = _seeded_study(tmp_path, THREE, 3, {m: [1, 1, 1, 1] for m in THREE})
    fig, ax = plt.subplots()
    figs.plot_curves(ax, data.runs, "reward", "episode reward")
    lines = {line.get_label(): line.get_color() for line in ax.get_lines()}
    bands = [c.get_facecolor()[0] for c in ax.collections]
    plt.close(fig)
    assert lines == {REGISTRY[m].label: REGISTRY[m].color for m in THREE}
    assert len(bands) == 3
    assert [tuple(b[:3]) for b in bands] == [to_rgba(REGISTRY[m].color)[:3] for m in THREE]
    grid, y = figs.seed_curves(data.runs["jedp"], "reward")
    assert y.shape == (3, figs.GRID_POINTS) and grid[0] == 100 and grid[-1] == 4000
    one = _study_data(tmp_path / "one")
    fig, ax = plt.subplots()
    figs.plot_curves(ax, one.runs, "reward", "episode reward")
    assert not ax.collections  # one seed: the curve, no band
    plt.close(fig)
    figs.write_figures(tmp_path, data, paper_values())
    assert (tmp_path / "fig3a_training_curves.png").stat().st_size > 0


def test_render_writes_the_report_and_a_summary_with_every_comparison(tmp_path, info):
    from jedp.report.study_report import render

    results = _seeded_results(tmp_path, THREE, 2, {"ppo": PPO_HITS, "jedp": JEDP_HITS, "framestack-ppo": PPO_HITS})
    summary = render(tmp_path, results, {**info, "seeds": 2}, [], figures=False)
    assert all(set(c) == {"claim", "paper", "ours", "verdict"} for c in summary["claims"])
    assert set(summary["claims_tested"]) == {c["claim"] for c in summary["claims"]}
    assert {c["method"] for c in summary["comparisons"]} == {"PPO-RL", "FrameStack-PPO"}
    assert all(c["sr_verdict"].startswith("exploratory (p = ") for c in summary["comparisons"])
    assert summary["claims_primary"] == list(cl.PRIMARY)
    md = (tmp_path / "report.md").read_text()
    assert "| Table I | FrameStack-PPO |" in md and (tmp_path / "report.html").exists()
    assert not (tmp_path / "fig3a_training_curves.png").exists()


def test_controllers_get_rows_and_comparisons_but_no_training(tmp_path, info):
    """``--methods ppo jedp jacobian``: the controller has a row in Table I, each Table II table and the vessel
    table (zero-shot only), JEDP-RL is compared with it in every evaluation but the fine-tuned one, and the
    training sections and figures stay the methods'."""
    from jedp.report.study_data import controllers_in, methods_in
    from jedp.report.study_report import render

    results = _seeded_results(tmp_path, METHODS, 5, {"ppo": [1, 2, 0, 3], "jedp": [3, 4, 2, 4]})
    branch = {"upper": {"SR": 25.0}, "lower": {"SR": 0.0}}
    for seed in results["seeds"]:  # a controller: evaluations on every seed's sequence, no runs
        ev = _target_metrics([0, 1, 0, 1])
        seed["table1"]["jacobian"] = ev
        for c in TABLE2:
            seed["table2"][c.key]["jacobian"] = ev
        seed["vessel"]["jacobian"] = {"zero_shot": ev, "zero_shot_branch": branch}
    assert methods_in(results) == METHODS and controllers_in(results) == ("jacobian",)
    data = StudyData.from_results(results)
    assert data.methods == METHODS and data.evaluated == (*METHODS, "jacobian")
    paper = paper_values()
    md = mdown.markdown(tmp_path, data, paper, cl.claims(data, paper), [], info)
    assert sum(line.startswith("| controller `jacobian` |") for line in md) == 1 + len(TABLE2) + 1
    vessel_row = next(line for line in md if line.startswith("| controller `jacobian` | 12.5"))
    assert "(upper 25.0 [25.0, 25.0] (25.0 / 25.0 / 25.0 / 25.0 / 25.0) / lower 0.0 [0.0, 0.0]" in vessel_row
    assert not any(line.startswith("| controller `jacobian` |") for line in mdown.learning_table(data))
    vs = [c for c in cl.comparisons(data) if c.method == "controller `jacobian`"]
    assert [c.evaluation for c in vs] == ["Table I", *(f"Table II {c.key}" for c in TABLE2), "vessel zero-shot"]
    agree = "exploratory (p = 0.0312 for, 1 against)"
    assert {c.sr_verdict for c in vs} == {agree} and {c.ae_verdict for c in vs} == {agree}
    (tmp_path / "report").mkdir()
    summary = render(tmp_path / "report", results, {**info, "seeds": 5}, [], figures=True)
    assert {c["method"] for c in summary["comparisons"]} == {"PPO-RL", "controller `jacobian`"}
    fig = figs.fig3b(data, paper)
    assert [t.get_text() for t in fig.axes[0].get_xticklabels()] == ["PPO-RL", "JEDP-RL"]
    plt.close(fig)


def test_learning_table_censors_and_fig3a_draws_every_seed(tmp_path):
    """Three seeds that succeed from the first episode: every run at plateau, each threshold reached at the
    first step; a run that never succeeds is censored at its budget and makes the mean a lower bound."""
    from jedp.runs.learning import learning

    data = _seeded_study(tmp_path, METHODS, 3, {m: [1, 1, 1, 1] for m in METHODS})
    assert data.at_plateau(METHODS) and data.conv == {m: [100, 100, 100] for m in METHODS}
    rows = mdown.learning_table(data)
    assert "| PPO-RL | 0 | yes | 1.00 / 1.00 / 0.00 | 100 | 100 | 100 | 100 |" in rows
    fig = figs.fig3a(data)
    ax = fig.axes[0]
    thin = [line for line in ax.get_lines() if line.get_linewidth() == 0.6]
    markers = [line for line in ax.get_lines() if line.get_marker() in ("o", "^", "*")]
    plt.close(fig)
    assert len(thin) == 2 * 3  # every seed's curve, both methods
    assert len(markers) == 2 * 3 and all(len(m.get_xdata()) == 3 for m in markers)
    never = learning(np.arange(1, 41) * 100, np.zeros(40))
    data.learning["ppo"][1] = never
    rows = mdown.learning_table(data)
    # Flat at 0 is a plateau too, however low: it "converged" where it started.
    assert "| PPO-RL | 1 | yes | 0.00 / 0.00 / 0.00 | > 4,000 | > 4,000 | > 4,000 | 100 |" in rows
    assert "| PPO-RL | mean | | | >= 1,400 (lower bound: 1 of 3 censored) |" in " ".join(rows)


def test_table1_shows_ae_over_all_and_over_successful_episodes(tmp_path, info):
    data = _seeded_study(tmp_path, METHODS, 2, {"ppo": PPO_HITS[:2], "jedp": JEDP_HITS[:2]})
    for s in data.seeds:
        s["table1"]["ppo"]["AE_success"] = 1.5
    lines = mdown.metrics_table(data, lambda s: s["table1"], {}, 15000)
    assert "AE [mm] all episodes | AE [mm] successful" in lines[0]
    ppo = next(line for line in lines if line.startswith("| PPO-RL |"))
    assert "| 1.50 [1.50, 1.50] (1.50 / 1.50) |" in ppo
    claim = next(c for c in cl.claims(data, paper_values()) if c.claim.startswith("Table I: JEDP-RL has lower average"))
    assert "successful episodes" in claim.claim and "over all episodes" in claim.ours


def test_report_html_references_only_files_that_exist_and_opens_with_key_findings(tmp_path, info):
    """Every image and link report.html references exists beside it (what scripts/check_report_page.py checks in
    CI, where headless Chromium also renders the page); the report opens with its three key findings."""
    import sys

    from jedp.report.study_report import render

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))
    from check_report_page import missing_targets

    results = _seeded_results(tmp_path, METHODS, 2, {"ppo": PPO_HITS, "jedp": JEDP_HITS})
    (tmp_path / "report").mkdir()
    render(tmp_path / "report", results, {**info, "seeds": 2}, ["video_stomach_jedp.gif"], figures=True)
    (tmp_path / "report" / "video_stomach_jedp.gif").write_bytes(b"GIF89a")
    assert missing_targets(tmp_path / "report" / "report.html") == []
    (tmp_path / "report" / "fig5_vessel.png").unlink()
    assert missing_targets(tmp_path / "report" / "report.html") == ["fig5_vessel.png"]
    md = (tmp_path / "report" / "report.md").read_text().splitlines()
    assert md[2] == "> **Key findings**" and [line[:5] for line in md[4:7]] == ["> 1. ", "> 2. ", "> 3. "]
    assert "4 primary claims" in md[4] and "7 seeds are needed" in md[4]
