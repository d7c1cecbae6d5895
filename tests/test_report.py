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
import pytest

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


def _write_run(folder: Path, n: int = 40, success: float = 0.0) -> str:
    """A run folder holding only ``episodes.csv``: a rising reward and a constant success flag."""
    folder.mkdir(parents=True)
    with (folder / "episodes.csv").open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=EPISODE_FIELDS)
        w.writeheader()
        for i in range(n):
            w.writerow(
                {
                    "step": 100 * (i + 1),
                    "episode": i + 1,
                    "reward": -50.0 + i,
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
        conv={m: [None] for m in methods},
        ns_after={m: [NAN] for m in methods},
        ratio=[NAN] if set(METHODS) <= set(methods) else [],
        best_len={m: [100.0] for m in methods},
        zero_shot={m: [0.0] for m in methods},
        finetuned={m: [0.0] for m in methods},
    )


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
    assert balance[0].count("<td>") == 4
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
    lo, hi = fig.axes[1].get_ylim()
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
@pytest.mark.parametrize("diffs", [[0.0], [0.0, 0.0, 0.0], [0.0, NAN]])
@pytest.mark.parametrize("direction", [+1, -1])
def test_tie_is_not_support(diffs, direction):
    v = stats.verdict(diffs, direction)
    assert not v.startswith("supported")
    assert "tie" in v


def test_one_positive_seed_is_supported_without_ci():
    assert stats.verdict([5.0], +1) == "supported (1 seed, no CI)"
    assert stats.verdict([5.0], -1) == "not supported (1 seed, no CI)"


def test_several_seeds_keep_their_verdicts():
    assert stats.verdict([4.0, 5.0, 6.0], +1) == "supported"
    assert stats.verdict([-4.0, -5.0, -6.0], +1) == "contradicted"
    assert stats.verdict([-4.0, 5.0, 6.0], +1) == "inconclusive (CI spans 0)"
    assert stats.verdict([NAN], +1) == "no data"


def test_table1_sr_tie_is_not_supported(data):
    """0 % vs 0 % SR in Table I used to read "supported" (the call site added 1e-9 to every difference)."""
    claims = {c: v for c, _, _, v in cl.claims(data, paper_values())}
    v = claims["Table I: JEDP-RL SR >= PPO-RL SR on unseen targets"]
    assert v == "not supported (tie, 1 seed, no CI)"
    # Every number in this fake study is tied or missing, so no claim may read as supported.
    assert all(not v.startswith("supported") for v in claims.values())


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
    claims = {c: p for c, p, _, _ in cl.claims(data, paper)}
    assert claims["Vessel fine-tuned: JEDP-RL SR > PPO-RL SR"] == "77 vs 50 %"
    assert claims["JEDP-RL converges faster than PPO-RL"].startswith("9.9x")
    assert claims["JEDP-RL needs fewer navigation steps after convergence"] == "26 vs 52 (-100 %)"
    md = "\n".join(mdown.markdown(tmp_path, data, paper, list(cl.claims(data, paper)), [], info))
    assert "fine-tuned SR 77 % vs 50 %" in md and "= 9.9)" in md and "(paper 52 / 26)" in md


# ---------------------------------------------------------------------------------------------- methods
def test_report_renders_whatever_methods_ran(tmp_path, info):
    """Tables and figures loop over the methods in the results; the paper's claims need both of its methods."""
    data = _study_data(tmp_path, methods=("jedp",))
    paper = paper_values()
    assert cl.claims(data, paper) == []
    md = mdown.markdown(tmp_path, data, paper, [], [], info)
    rows = [line for line in md if line.startswith("| JEDP-RL |")]
    assert len(rows) == 1 + len(TABLE2) + 1  # Table I, Table II, vessel
    assert not any(line.startswith("| PPO-RL |") for line in md)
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
