"""Subprocess smoke runs of every CLI command (what a user types)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

JEDP = [sys.executable, "-m", "jedp.cli.main"]


def run(*args, timeout=600, check=True):
    proc = subprocess.run([*JEDP, *args], capture_output=True, text=True, timeout=timeout)
    if check:
        assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    return proc


def test_help_lists_every_command():
    out = run("--help").stdout
    for cmd in ("rollout", "targets", "train", "evaluate", "reproduce"):
        assert cmd in out


def test_rollout_prints_metrics_and_writes_a_picture(tmp_path):
    out = run("rollout", "--episodes", "2", "--out", str(tmp_path)).stdout
    assert "SR" in out and "AE" in out
    assert (tmp_path / "rollout.png").stat().st_size > 10_000
    data = json.loads((tmp_path / "rollout.json").read_text())
    assert data["metrics"]["episodes"] == 2


def test_targets_regenerates_the_shipped_lists(tmp_path):
    run("targets", "--anatomy", "stomach", "--out", str(tmp_path))
    from jedp.envs.targets import data_path

    new = json.loads((tmp_path / "stomach.json").read_text())
    shipped = json.loads(data_path("stomach").read_text())
    assert new["A"] == shipped["A"] and new["B"] == shipped["B"]


def test_bad_input_gives_a_clear_error(tmp_path):
    proc = run("train", "--resume", str(tmp_path / "nothing"), check=False)
    assert proc.returncode == 2 and "not a run folder" in proc.stderr
    proc = run("rollout", "--young-modulus", "-5", "--out", str(tmp_path), check=False)
    assert proc.returncode == 2 and "young_modulus" in proc.stderr
    proc = run("train", "--method", "magic", check=False)
    assert proc.returncode != 0 and "invalid choice" in proc.stderr


@pytest.fixture(scope="module")
def trained_ppo(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("cli_runs")
    run("train", "--method", "ppo", "--steps", "512", "--n-envs", "1", "--out", str(out), "--no-progress")
    (run_dir,) = out.iterdir()
    return run_dir


def test_train_and_evaluate_from_the_command_line(trained_ppo, tmp_path):
    assert (trained_ppo / "model.zip").exists()
    out_json = tmp_path / "eval.json"
    out = run(
        "evaluate",
        str(trained_ppo),
        "--target-list",
        "B",
        "--steps",
        "200",
        "--young-modulus",
        "25000",
        "--out",
        str(out_json),
    ).stdout
    assert "overall" in out
    res = json.loads(out_json.read_text())
    assert res["steps_run"] == 200 and res["target_list"] == "B"
    assert res["env_kwargs"]["young_modulus"] == 25000
    assert set(res["overall"]) >= {"SR", "AE", "NS", "TL", "TL_probe"}
    assert "code_version" in res


def test_evaluating_a_ppo_model_with_a_jedp_env_fails_clearly(trained_ppo, tmp_path):
    import yaml

    cfg = yaml.safe_load((trained_ppo / "config.yaml").read_text())
    cfg["train"]["method"] = "jedp"
    fake = tmp_path / "fake_run"
    fake.mkdir()
    (fake / "config.yaml").write_text(yaml.safe_dump(cfg))
    for name in ("model.zip", "vecnormalize.pkl"):
        (fake / name).write_bytes((trained_ppo / name).read_bytes())
    proc = run("evaluate", str(fake), "--steps", "10", check=False)
    assert proc.returncode == 2
    assert "15-D" in proc.stderr and "90-D" in proc.stderr
