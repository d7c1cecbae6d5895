"""``jedp reproduce --budget smoke`` end to end: every table, plot and the summary, and resumability."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest

CLAIM_KEYS = {"claim", "paper", "ours", "verdict"}


def reproduce(out, budget: str = "smoke", timeout: int = 1500) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "jedp.cli.main", "reproduce", "--budget", budget, "--out", str(out)]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    out = tmp_path_factory.mktemp("study")
    t0 = time.time()
    proc = reproduce(out, timeout=1500)
    assert proc.returncode == 0, proc.stderr[-4000:]
    return out, time.time() - t0


def test_report_folder_is_complete(smoke):
    out, _ = smoke
    for name in (
        "report.md",
        "report.html",
        "results.json",
        "state.json",
        "fig3a_training_curves.png",
        "fig3b_navigation_steps.png",
        "fig5_vessel.png",
    ):
        assert (out / name).exists(), name
        assert (out / name).stat().st_size > 0
    md = (out / "report.md").read_text()
    for heading in ("Claims, one by one", "Table I", "Table II", "Vessel", "Where every number comes from"):
        assert heading in md
    assert "paper SR / AE / NS / TL" in md


def test_results_schema(smoke):
    out, _ = smoke
    res = json.loads((out / "results.json").read_text())
    assert res["info"]["budget"] == "smoke"
    assert len(res["claims"]) >= 10
    assert all(set(c) == CLAIM_KEYS for c in res["claims"])
    seed = res["seeds"][0]
    assert set(seed["table1"]) == {"ppo", "jedp"}
    assert set(seed["table2"]) == {"peristalsis_x2_altered_tissue", "robot_E_10000", "robot_E_25000"}
    for m in ("ppo", "jedp"):
        assert set(seed["table1"][m]) >= {"SR", "AE", "NS", "TL", "TL_probe"}
        v = seed["vessel"][m]
        assert {"zero_shot", "finetuned", "finetuned_branch"} <= set(v)
        assert set(v["finetuned_branch"]) >= {"upper", "lower", "ratio"}
    assert set(res["convergence_steps"]) == {"ppo", "jedp"}
    evals = json.loads((out / "state.json").read_text())["evals"]
    assert len(evals) == 2 * (1 + 3 + 2)
    for path in evals.values():
        e = json.loads(Path(path).read_text())
        assert e["total_steps"] == 300 and e["steps_run"] == 300


def test_videos_or_a_reason(smoke):
    out, _ = smoke
    videos = json.loads((out / "results.json").read_text())["videos"]
    gifs = [v for v in videos if v.endswith(".gif")]
    if gifs:
        assert len(gifs) == 4
        for g in gifs:
            assert (out / g).stat().st_size > 1000
    else:
        assert videos and "skipped" in videos[0]


def test_rerun_reuses_finished_work(smoke):
    out, first = smoke
    state = json.loads((out / "state.json").read_text())
    t0 = time.time()
    proc = reproduce(out, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    again = json.loads((out / "state.json").read_text())
    assert again["runs"] == state["runs"]  # no run was trained again
    assert again["evals"] == state["evals"]
    assert time.time() - t0 < first
    proc = reproduce(out, "quick", timeout=120)
    assert proc.returncode == 2 and "holds a study" in proc.stderr
