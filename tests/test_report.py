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

from jedp.report import study_report as sr
from jedp.train.callbacks import EPISODE_FIELDS

NAN = float("nan")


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


@pytest.fixture
def data(tmp_path) -> sr.StudyData:
    """One seed of a smoke-sized study: 0 % SR everywhere, no convergence, NS after convergence n/a."""
    runs = {k: _write_run(tmp_path / k) for k in ("ppo", "jedp", "vessel_ppo", "vessel_jedp")}
    branch = {"upper": {"SR": 0.0}, "lower": {"SR": 0.0}, "ratio": NAN}
    seed = {
        "seed": 0,
        "runs": runs,
        "table1": {m: _metrics(0.0) for m in sr.METHODS},
        "table2": {c: {m: _metrics(0.0) for m in sr.METHODS} for c in sr.paper_values()["table2"] if c != "source"},
        "vessel": {
            m: {"zero_shot": _metrics(0.0), "finetuned": _metrics(0.0), "finetuned_branch": branch} for m in sr.METHODS
        },
    }
    return sr.StudyData(
        seeds=[seed],
        runs={m: [runs[m]] for m in sr.METHODS},
        vessel_runs={m: [runs[f"vessel_{m}"]] for m in sr.METHODS},
        conv={m: [None] for m in sr.METHODS},
        ns_after={m: [NAN] for m in sr.METHODS},
        ratio=[NAN],
        best_len={m: [100.0] for m in sr.METHODS},
        zero_shot={m: [0.0] for m in sr.METHODS},
        finetuned={m: [0.0] for m in sr.METHODS},
    )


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
    sr._write_html(tmp_path, SAMPLE_MD)
    page = (tmp_path / "report.html").read_text()
    assert "<h1>Report</h1>" in page
    assert "<th>claim</th>" in page
    assert "<strong>bold</strong>" in page and "<strong>supported</strong>" in page
    assert "<code>code span</code>" in page
    assert '<a href="video.gif">video.gif</a>' in page
    assert '<img src="fig.png" alt="training curves"' in page
    assert "**" not in page and "`" not in page
    assert "<style>" in page


def test_full_report_html_keeps_table_rows_whole(tmp_path, data):
    """The branch-balance claim has "|SR_up - SR_low|" in its text: it must not split the claims row."""
    paper = sr.paper_values()
    claims = sr._claims(data, paper)
    info = {
        "command": "jedp reproduce --budget smoke",
        "budget": "smoke",
        "budget_steps": {"train_steps": 1000, "finetune_steps": 500, "eval_steps": 300},
        "seeds": 1,
        "machine": "test",
        "wall_s_total": 60.0,
    }
    md = sr._markdown(tmp_path, data, paper, claims, ["video_stomach_ppo.gif"], info)
    sr._write_html(tmp_path, md)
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
    sr._plot_curves(ax, data.runs, "success", "success rate (smoothed)", rate=True)
    lo, hi = ax.get_ylim()
    plt.close(fig)
    assert lo >= 0
    assert hi >= 1


def test_fig3a_success_panel_starts_at_zero(data):
    fig = sr._fig3a(data)
    lo, hi = fig.axes[1].get_ylim()
    plt.close(fig)
    assert lo >= 0 and hi >= 1


def test_fig5c_sr_bars_start_at_zero(data):
    fig = sr._fig5(data)
    lo, hi = fig.axes[2].get_ylim()
    plt.close(fig)
    assert lo >= 0 and hi >= 100


def test_fig3b_says_na_for_missing_values(data):
    fig = sr._fig3b(data, sr.paper_values())
    texts = [t.get_text() for t in fig.axes[0].texts]
    plt.close(fig)
    assert texts.count("n/a") == 2


def test_fig3b_writes_our_values(data):
    data.ns_after = {"ppo": [31.0], "jedp": [NAN]}
    fig = sr._fig3b(data, sr.paper_values())
    texts = [t.get_text() for t in fig.axes[0].texts]
    plt.close(fig)
    assert "31.0" in texts and "n/a" in texts


def test_write_figures_saves_all(tmp_path, data):
    sr._write_figures(tmp_path, data, sr.paper_values())
    for name in ("fig3a_training_curves.png", "fig3b_navigation_steps.png", "fig5_vessel.png"):
        assert (tmp_path / name).stat().st_size > 0


# ---------------------------------------------------------------------------------------------- verdicts
@pytest.mark.parametrize("diffs", [[0.0], [0.0, 0.0, 0.0], [0.0, NAN]])
@pytest.mark.parametrize("direction", [+1, -1])
def test_tie_is_not_support(diffs, direction):
    v = sr.verdict(diffs, direction)
    assert not v.startswith("supported")
    assert "tie" in v


def test_one_positive_seed_is_supported_without_ci():
    assert sr.verdict([5.0], +1) == "supported (1 seed, no CI)"
    assert sr.verdict([5.0], -1) == "not supported (1 seed, no CI)"


def test_several_seeds_keep_their_verdicts():
    assert sr.verdict([4.0, 5.0, 6.0], +1) == "supported"
    assert sr.verdict([-4.0, -5.0, -6.0], +1) == "contradicted"
    assert sr.verdict([-4.0, 5.0, 6.0], +1) == "inconclusive (CI spans 0)"
    assert sr.verdict([NAN], +1) == "no data"


def test_table1_sr_tie_is_not_supported(data):
    """0 % vs 0 % SR in Table I used to read "supported" (the call site added 1e-9 to every difference)."""
    claims = {c: v for c, _, _, v in sr._claims(data, sr.paper_values())}
    v = claims["Table I: JEDP-RL SR >= PPO-RL SR on unseen targets"]
    assert v == "not supported (tie, 1 seed, no CI)"
    # Every number in this fake study is tied or missing, so no claim may read as supported.
    assert all(not v.startswith("supported") for v in claims.values())
