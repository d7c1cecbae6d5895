"""``benchmarks/baselines.py``: the baselines table is made from the study folder's own stages and reused."""

from __future__ import annotations

import argparse
import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "benchmarks" / "baselines.py"


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(SCRIPT), *args], cwd=ROOT, capture_output=True, text=True, timeout=600)


def test_baselines_table_from_one_run_of_every_group(tmp_path):
    study, out = tmp_path / "study", tmp_path / "baselines.md"
    args = ["--budget", "smoke", "--anatomies", "v0", "--seeds", "1", "--learners", "ppo"]
    args += ["--ablations", "ppo-absolute", "--setting-ablations", "jedp-tip", "--controllers", "random"]
    args += ["--controller-seeds", "2", "--study", str(study), "--out", str(out)]
    # A controller evaluation cached by an earlier version of the script (seed 0's sequence) is adopted as the
    # study's stage result, not run again: its made-up SR shows in the table.
    legacy = {"overall": {"SR": 42.0, "AE": 1.0, "NS": 10.0, "TL_decision": 5.0, "TL": 6.0}, "controller": "random"}
    (study / "controllers").mkdir(parents=True)
    (study / "controllers" / "controller_random_table1.json").write_text(json.dumps(legacy))
    first = _run(*args)
    assert first.returncode == 0, first.stderr[-3000:]
    table = out.read_text()
    # One table per condition (Table I and the three Table II ones), each with every group's row.
    assert table.count("| decision-maker |") == 4
    for row in ("controller `random`", "PPO-RL (`ppo`)", "(`ppo-absolute`)", "JEDP-RL, features=tip"):
        assert table.count(row) == 4, row
    state = json.loads((study / "state.json").read_text())
    assert {"stomach_ppo_s0", "stomach_ppo-absolute_s0", "ablation_jedp-tip_s0"} <= set(state["runs"])
    assert len(state["evals"]) == 3 * 4 + 2 * 4  # three trained rows, and the controller on two sequences
    assert json.loads((study / "evals" / "table1_random_s0.json").read_text()) == legacy
    t1 = table[: table.index("| decision-maker |", table.index("| decision-maker |") + 1)]
    # (42 + 0) / 2: seed 1's sequence ran; the t-interval over two sequences is wide, and both values show.
    assert "| controller `random` | 2 | 21.0 [-245.8, 287.8] (42.0 / 0.0) |" in t1
    # A second call trains nothing and evaluates nothing: the same table from the folder's finished stages.
    mtimes = {p: p.stat().st_mtime_ns for p in study.rglob("*.json") if p.name != "state.json"}
    second = _run(*args)
    assert second.returncode == 0, second.stderr[-3000:]
    assert {p: p.stat().st_mtime_ns for p in mtimes} == mtimes
    strip = [line for line in out.read_text().splitlines() if "this call" not in line]
    assert strip == [line for line in table.splitlines() if "this call" not in line]


@pytest.mark.parametrize("flag", [["--address", "HEAD:6379"], ["--executor", "dask"]])
def test_baselines_refuses_bad_executor_options(tmp_path, flag):
    res = _run("--study", str(tmp_path / "s"), "--out", str(tmp_path / "b.md"), *flag)
    assert res.returncode == 2
    assert "--address is for --executor ray" in res.stderr or "invalid choice" in res.stderr
    assert not (tmp_path / "s").exists()


def _baselines_module():
    spec = importlib.util.spec_from_file_location("baselines_benchmark", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_with_study_seeds_plans_the_study_grid_and_the_baselines_in_one_run():
    """``--with-study-seeds N``: one executor run holds every stage of ``jedp reproduce --seeds N`` and every
    baseline stage, the ones they share (PPO-RL's and JEDP-RL's trainings and Table I/II evaluations) once."""
    from jedp.study import StudyConfig, build_grid, dependency_order

    baselines = _baselines_module()
    args = argparse.Namespace(
        budget="smoke", anatomies="v1", n_envs=2, seeds=3, learners=["ppo", "jedp", "framestack-ppo"],
        ablations=["jedp-drift"], setting_ablations=["jedp-tip"], controllers=["random"], controller_seeds=1,
        with_study_seeds=0, setting_ablation_seeds=[], study="reports/no-such-study",
    )  # fmt: skip
    _, _, alone = baselines.plan(args)
    args.with_study_seeds = 5
    _, groups, stages = baselines.plan(args)
    keys = [s.key for s in stages]
    assert len(keys) == len(set(keys))
    study = build_grid(StudyConfig(budget="smoke", seeds=5, n_envs=2))
    assert {s.key for s in study} | {s.key for s in alone} == set(keys)
    assert {"stomach_jedp_s4", "vessel_finetuned_ppo_s4", "stomach_framestack-ppo_s2", "table1_random_s0"} <= set(keys)
    shared = {s.key for s in study} & {s.key for s in alone}
    assert "stomach_ppo_s0" in shared and "table1_jedp_s2" in shared and "stomach_jedp_s3" not in shared
    assert [s.key for s in dependency_order(stages)]  # a valid DAG
    assert [names for _, names, _ in groups] == [
        ["random"],
        ["ppo", "jedp", "framestack-ppo"],
        ["jedp-drift"],
        ["jedp-tip"],
    ]


def test_setting_ablation_seeds_add_trainings_and_keep_seed_0s_keys():
    """``--setting-ablation-seeds 3`` trains seeds 0-2 of a setting ablation; seed 0 keeps the key an earlier
    one-seed call recorded, so its training and evaluations are reused."""
    baselines = _baselines_module()
    from jedp.study import StudyConfig

    config = StudyConfig(budget="smoke", seeds=1, methods=("jedp",), n_envs=2)
    one = {s.key for s in baselines.setting_ablation_stages(config, ["jedp-snapshot"])}
    three = baselines.setting_ablation_stages(config, ["jedp-snapshot"], 3)
    trains = [s for s in three if s.kind == "train"]
    assert [s.params["seed"] for s in trains] == [0, 1, 2]
    assert all(s.params["jacobian"]["mode"] == "snapshot" for s in trains)
    assert one <= {s.key for s in three} and "table1_jedp-snapshot_s2" in {s.key for s in three}


def test_setting_ablation_seeds_parse_per_name_and_refuse_nonsense():
    baselines = _baselines_module()
    assert baselines.setting_ablation_seeds([], "jedp-tip") == 1
    assert baselines.setting_ablation_seeds(["jedp-snapshot=3"], "jedp-snapshot") == 3
    assert baselines.setting_ablation_seeds(["jedp-snapshot=3"], "jedp-tip") == 1
    assert baselines.setting_ablation_seeds(["2", "jedp-tip=4"], "jedp-tip") == 4
    with pytest.raises(SystemExit):
        baselines.parse_args(["--setting-ablation-seeds", "jedp-nothing=3"])
    with pytest.raises(SystemExit):
        baselines.parse_args(["--setting-ablation-seeds", "0"])
