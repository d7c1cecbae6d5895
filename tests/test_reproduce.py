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


def _comparable(results: dict) -> list[dict]:
    """The study's numbers, without the run folders' paths."""
    return [{k: v for k, v in seed.items() if k != "runs"} for seed in results["seeds"]]


def test_killed_at_every_stage_completes_with_the_uninterrupted_results(smoke, tmp_path):
    """SIGKILL inside each training (after a checkpoint), inside an evaluation and inside the fine-tune
    before its first checkpoint; each rerun of the same command picks up, and the last one ends with the
    same numbers as the uninterrupted study (exact resume)."""
    import os

    from jedp.report.reproduce import KILL_AT_STEP_ENV, STOMACH, VESSEL, _steps_trained
    from jedp.train.callbacks import read_episodes

    reference, _ = smoke
    n_envs = os.cpu_count() or 1
    train, evaluation = _steps_trained(STOMACH, 2048, n_envs), 300
    assert _steps_trained(VESSEL, 1024, n_envs) > 300  # the fine-tune's first checkpoint comes later
    kill_at = [
        1500,  # PPO-RL training, after its checkpoint at 1024
        train + 1500,  # JEDP-RL training
        2 * train + evaluation + 150,  # the first Table II evaluation (episodes are at most 100 steps)
        2 * train + 5 * evaluation + 300,  # PPO-RL's vessel fine-tune, before its first checkpoint
    ]
    out = tmp_path / "study"
    cmd = [sys.executable, "-m", "jedp.cli.main", "reproduce", "--budget", "smoke", "--out", str(out)]
    for k in kill_at:
        proc = subprocess.run(
            cmd, capture_output=True, text=True, timeout=900, env={**os.environ, KILL_AT_STEP_ENV: str(k)}
        )
        assert proc.returncode == -9, f"not killed at {k}: {proc.stderr[-2000:]}"
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=1500)
    assert proc.returncode == 0, proc.stderr[-4000:]
    assert "Traceback" not in proc.stderr

    ours, theirs = (json.loads((d / "results.json").read_text()) for d in (out, reference))
    assert _comparable(ours) == _comparable(theirs)
    for key, run in ours["seeds"][0]["runs"].items():
        ref_run = theirs["seeds"][0]["runs"][key]
        rows, ref_rows = (
            [{k: v for k, v in r.items() if k != "wall_s"} for r in read_episodes(Path(r) / "episodes.csv")]
            for r in (run, ref_run)
        )
        assert rows == ref_rows, key  # no lost or duplicated episode rows
    state = json.loads((out / "state.json").read_text())
    assert len(state["timing"]) == len(kill_at) + 1  # every session's wall time is counted
    sessions = [state["timing"][k] for k in sorted(state["timing"])]
    # The report (written during the last session) counts the killed sessions too.
    assert sum(sessions[:-1]) < ours["info"]["wall_s_total"] <= sum(sessions)
