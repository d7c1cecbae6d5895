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
    for cmd in ("rollout", "targets", "train", "evaluate", "reproduce", "status"):
        assert cmd in out


def test_rollout_prints_metrics_and_writes_a_picture(tmp_path):
    out = run("rollout", "--episodes", "2", "--out", str(tmp_path)).stdout
    assert "SR" in out and "AE" in out
    assert (tmp_path / "rollout.png").stat().st_size > 10_000
    data = json.loads((tmp_path / "rollout.json").read_text())
    assert data["metrics"]["episodes"] == 2


def test_targets_regenerates_the_shipped_lists(tmp_path):
    run("targets", "--anatomy", "stomach", "--out", str(tmp_path))
    from jedp.anatomies import get_anatomy

    new = json.loads((tmp_path / "stomach.json").read_text())
    shipped = json.loads(get_anatomy("stomach").targets_path().read_text())
    assert new["A"] == shipped["A"] and new["B"] == shipped["B"]


def test_bad_input_gives_a_clear_error(tmp_path):
    proc = run("train", "--resume", str(tmp_path / "nothing"), check=False)
    assert proc.returncode == 2 and "nothing: does not exist" in proc.stderr
    proc = run("train", "--resume", str(tmp_path), check=False)
    assert proc.returncode == 2 and "is not a run folder (no config.yaml)" in proc.stderr
    proc = run("rollout", "--young-modulus", "-5", "--out", str(tmp_path), check=False)
    assert proc.returncode == 2 and "--young-modulus: must be > 0, got -5" in proc.stderr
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
    assert res["machine"]["cpu"] and res["machine"]["mujoco"] and res["machine"]["cores"] >= 1  # where it was made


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


# ---------------------------------------------------------------- bad input: one line, exit 2, nothing written
@pytest.fixture(scope="module")
def workspace(trained_ppo, tmp_path_factory) -> dict[str, Path]:
    """Files the bad-input cases point at: a plain file, a run with a truncated vecnormalize.pkl, a JEDP-RL
    (features all) run folder, an existing evaluation JSON."""
    import shutil

    import yaml

    root = tmp_path_factory.mktemp("bad_input")
    (root / "a_file").write_text("not a folder\n")
    corrupt = root / "corrupt_run"
    shutil.copytree(trained_ppo, corrupt)
    blob = (corrupt / "vecnormalize.pkl").read_bytes()
    (corrupt / "vecnormalize.pkl").write_bytes(blob[: len(blob) // 2])
    jedp_run = root / "jedp_run"
    shutil.copytree(trained_ppo, jedp_run)
    cfg = yaml.safe_load((jedp_run / "config.yaml").read_text())
    cfg["train"]["method"] = "jedp"
    cfg["train"]["jacobian"]["features"] = "all"
    (jedp_run / "config.yaml").write_text(yaml.safe_dump(cfg))
    (root / "eval.json").write_text("{}\n")
    return {"root": root, "ppo_run": trained_ppo, "corrupt": corrupt, "jedp_run": jedp_run}


BAD_INPUT = {
    "evaluate, unknown env": (["evaluate", "{ppo_run}", "--env", "JEDP/Nope-v0"], "JEDP/Nope-v0"),
    "rollout, unknown env": (["rollout", "--env", "JEDP/Nope-v0"], "JEDP/Nope-v0"),
    "train, unknown env": (["train", "--env", "JEDP/Nope-v0", "--steps", "512"], "JEDP/Nope-v0"),
    "train, --out is a file": (["train", "--out", "{root}/a_file", "--steps", "512"], "a_file"),
    "reproduce, --out is a file": (["reproduce", "--out", "{root}/a_file"], "a_file"),
    "evaluate, truncated vecnormalize.pkl": (["evaluate", "{corrupt}", "--steps", "10"], "vecnormalize.pkl"),
    "evaluate, --out exists": (["evaluate", "{ppo_run}", "--out", "{root}/eval.json"], "--force"),
    "fine-tune, other method": (["train", "--finetune", "{ppo_run}", "--method", "jedp"], "--method ppo"),
    "fine-tune, other features": (
        ["train", "--finetune", "{jedp_run}", "--method", "jedp", "--features", "tip"],
        "--features all",
    ),
    "rollout, negative episodes": (["rollout", "--episodes", "-5"], "-5"),
    "rollout, negative modulus": (["rollout", "--young-modulus", "-5"], "--young-modulus: must be > 0"),
    "train, resume a missing folder": (["train", "--resume", "{root}/nothing"], "nothing: does not exist"),
    "train, unknown method": (["train", "--method", "magic"], "magic"),
}


def _tree(*roots: Path) -> dict[str, tuple[int, int]]:
    return {str(p): (p.stat().st_size, p.stat().st_mtime_ns) for root in roots for p in sorted(root.rglob("*"))}


@pytest.mark.parametrize("case", list(BAD_INPUT))
def test_bad_input_is_one_line_exit_2_and_writes_nothing(workspace, case):
    args, named = BAD_INPUT[case]
    args = [a.format(**workspace) for a in args]
    cwd = workspace["root"]  # default output folders (runs/, reports/) would land here
    before = _tree(cwd, workspace["ppo_run"])
    proc = subprocess.run([*JEDP, *args], capture_output=True, text=True, timeout=300, cwd=cwd)
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr
    last = proc.stderr.strip().splitlines()[-1]
    assert last.startswith(f"jedp {args[0]}: error: "), last
    assert named in last, last
    assert _tree(cwd, workspace["ppo_run"]) == before


@pytest.mark.parametrize("command", ["rollout", "targets", "train", "evaluate", "reproduce", "status", "demo"])
def test_every_help_has_one_defaults_style_ranges_and_examples(command):
    import re

    text = run(command, "--help").stdout
    assert "examples:\n  jedp " + command in text
    assert not re.search(r"\(defaults? [^:]", text), text  # only "(default: X)"
    assert "(default: 2) (default" not in text
    if command in ("train", "evaluate", "rollout"):
        assert re.search(r"--peristalsis-scale.*?\(default: 1\)", text, flags=re.S)
        assert re.search(r"--target-list.*?\(default: [AB]\)", text, flags=re.S)
        assert "[>= 0, < 0.5]" in text  # --poisson-ratio's range
