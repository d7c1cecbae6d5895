"""``jedp status``: a study folder's stages read as done, part-done or not started, without touching the folder."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from jedp.study import V0_ENVS, StudyConfig
from jedp.study.status import DONE, PARTIAL, PENDING, config_of, read_state, status_markdown, study_status


def _write(path: Path, data: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data))


def _study(tmp_path: Path) -> tuple[Path, StudyConfig]:
    """A smoke study on v0: seed 0's PPO-RL trained and its Table I done, JEDP-RL at a checkpoint; seed 1 empty."""
    config = StudyConfig("smoke", 2, ("ppo", "jedp"), *V0_ENVS)
    out = tmp_path / "study"
    ppo, jedp = out / "runs" / "ppo_run", out / "runs" / "jedp_run"
    _write(ppo / "summary.json", {"num_timesteps": 10**6})
    _write(jedp / "checkpoints" / "latest.json", {"checkpoint": "ckpt_0000001024", "num_timesteps": 1024})
    _write(out / "evals" / "table1_ppo_s0.json", {"overall": {"SR": 75.0}})
    _write(
        out / "state.json",
        {
            "settings": config.settings(),
            # Recorded as the driver saw them: one relative to another working directory, which status relocates.
            "runs": {"stomach_ppo_s0": str(ppo), "stomach_jedp_s0": "elsewhere/study/runs/jedp_run"},
            "evals": {"table1_ppo_s0": str(out / "evals" / "table1_ppo_s0.json")},
            "timing": {"session_1": 600.0, "session_2": 300.0},
        },
    )
    return out, config


def test_stages_read_as_done_part_done_or_pending(tmp_path):
    out, config = _study(tmp_path)
    states = {s.stage.key: s for s in study_status(out)}
    assert states["stomach_ppo_s0"].state == DONE
    assert states["table1_ppo_s0"].state == DONE and states["table1_ppo_s0"].sr == 75.0
    assert (states["stomach_jedp_s0"].state, states["stomach_jedp_s0"].steps_done) == (PARTIAL, 1024)
    assert states["table1_jedp_s0"].state == PENDING and states["stomach_ppo_s1"].state == PENDING
    assert len(states) == len(study_status(out, config))


def test_markdown_has_a_table_per_seed_and_leaves_the_folder_as_it_was(tmp_path):
    out, _ = _study(tmp_path)
    before = (out / "state.json").read_bytes()
    text = status_markdown(out)
    assert (out / "state.json").read_bytes() == before
    assert "## seed 0" in text and "## seed 1" in text and "15.0 min of study time over 2 session(s)" in text
    # Where the evaluations were made (this one predates machine records) and where status runs.
    assert "- Evaluations made on: not recorded" in text and "- This machine: " in text
    seed0 = text.split("## seed 1")[0].splitlines()
    rows = {line.split("|")[1].strip(): line for line in seed0 if line.startswith("| ")}
    assert "| 75.0 |" in rows["ppo"] and "1,024 / " in rows["jedp"]


def test_cli_prints_the_status_and_refuses_a_folder_without_a_study(tmp_path):
    out, _ = _study(tmp_path)
    cmd = [sys.executable, "-m", "jedp.cli.main", "status"]
    proc = subprocess.run([*cmd, str(out), "--methods", "ppo", "random"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "| random |" in proc.stdout and "| jedp |" not in proc.stdout
    proc = subprocess.run([*cmd, str(tmp_path)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "holds no study" in proc.stderr


def test_naming_controllers_only_shows_their_rows(tmp_path):
    # A study needs a method: the folder's methods stay in the config, only the named rows are shown.
    out, _ = _study(tmp_path)
    config = config_of(read_state(out), names=["random"])
    assert config.methods == ("ppo", "jedp") and config.controllers == ("random",)
    rows = {
        line.split("|")[1].strip()
        for line in status_markdown(out, config, rows=["random"]).splitlines()
        if line.startswith("| ")
    }
    assert rows == {"", "random"}


def test_a_config_comes_back_from_the_settings_a_folder_pins():
    for config in (
        StudyConfig(),
        StudyConfig(rollout="auto"),
        StudyConfig("smoke", 3, ("ppo",), *V0_ENVS, n_envs=4, controllers=("random",), rollout="async"),
    ):
        assert StudyConfig.from_settings(config.settings()) == config
    # An older folder pinned budget and seeds only: the rest are the defaults, but for the rollout it trained with.
    assert StudyConfig.from_settings({"budget": "smoke", "seeds": 2}) == StudyConfig("smoke", 2, rollout="lockstep")


def test_the_cost_section_adds_up_the_cpu_work_and_its_floor(tmp_path):
    out, _ = _study(tmp_path)
    assert "## cost" not in status_markdown(out)  # nothing measured yet
    state = read_state(out)
    state["cost"] = {
        "stomach_ppo_s0": {"wall_s": 300.0, "cpu_s": 540.0, "cpus": 2},
        "table1_ppo_s0": {"wall_s": 120.0, "cpu_s": 60.0, "cpus": 2},
    }
    (out / "state.json").write_text(json.dumps(state))
    text = status_markdown(out).split("## cost")[1]
    rows = {line.split("|")[1].strip(): line for line in text.splitlines() if line.startswith("| ")}
    assert set(rows) == {"stage", "stomach_ppo_s0", "table1_ppo_s0"}
    assert "| 5.0 | 9.0 | 1.80 |" in rows["stomach_ppo_s0"] and "| 2.0 | 1.0 | 0.50 |" in rows["table1_ppo_s0"]
    assert "**10.0 core-min**; on 2 CPU(s) no schedule runs them in under 5.0 min" in text


def test_status_names_every_grid_with_its_own_sessions_and_the_report(tmp_path):
    """A folder that also holds the baselines' grid: each grid is named with its settings, completion and its
    own sessions' time; the study grid is the one shown; the report's settings and time are printed beside."""
    out, config = _study(tmp_path)
    state = read_state(out)
    baselines = StudyConfig("smoke", 1, ("ppo", "framestack-ppo"), *V0_ENVS)
    state["settings"] = baselines.settings()  # the last writer's, as before grids were recorded
    state["grids"] = {
        "baselines": {"settings": baselines.settings(), "sessions": ["session_2"], "stages": ["table1_ppo_s0", "x"]},
        "study": {"settings": config.settings(), "sessions": ["session_1"]},
    }
    (out / "state.json").write_text(json.dumps(state))
    _write(
        out / "results.json",
        {"info": {"budget": "smoke", "seeds": 2, "methods": ["ppo", "jedp"], "wall_s_total": 540.0}},
    )
    text = status_markdown(out)
    assert text.startswith(f"# {out}: smoke budget, 2 seed(s)")  # the study grid, not the last writer's
    lines = text.splitlines()
    study = next(line for line in lines if line.startswith("- `study`"))
    base = next(line for line in lines if line.startswith("- `baselines`"))
    assert "2 seed(s), ppo jedp:" in study and "10.0 min of study time over 1 session(s)" in study
    assert "1 of 2 stages done" in base and "5.0 min of study time over 1 session(s)" in base
    assert "- report.md: written for smoke budget, 2 seed(s), ppo jedp, at 9.0 min" in text
