"""``jedp reproduce --budget smoke`` end to end: every table, plot and the summary, and resumability."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from jedp.runs.machine import machine_info, machine_line
from jedp.study import (
    EVALUATE,
    FINETUNE,
    TABLE2,
    TRAIN,
    TRAIN_ENV,
    TRANSFER_ENV,
    V0_ENVS,
    LocalExecutor,
    Stage,
    StudyConfig,
    build_grid,
    collect_results,
    dependency_order,
)

CLAIM_KEYS = {"claim", "paper", "ours", "verdict"}


def reproduce_cmd(out, budget: str = "smoke", anatomies: str = "v0") -> list[str]:
    """The study command; the pipeline's tests run the v0 anatomies (no contact: ~3x faster than v1)."""
    cmd = [sys.executable, "-m", "jedp.cli.main", "reproduce", "--budget", budget, "--out", str(out)]
    return [*cmd, "--anatomies", anatomies]


def no_videos(**extra: str) -> dict[str, str]:
    """The environment of a study that skips its videos (MUJOCO_GL=disable): rendering is a large share of a
    smoke report's time, and a test that checks no GIF need not pay for it."""
    return {**os.environ, "MUJOCO_GL": "disable", **extra}


def reproduce(out, budget: str = "smoke", timeout: int = 1500, anatomies: str = "v0") -> subprocess.CompletedProcess:
    return subprocess.run(reproduce_cmd(out, budget, anatomies), capture_output=True, text=True, timeout=timeout)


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
    # Where it was made: every evaluation on this machine, named in the report.
    here = machine_line(machine_info())
    assert f"Evaluations made on: {here} (12 results)." in md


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
    # The report's videos read the env ids from here, not from literals.
    assert (res["info"]["train_env"], res["info"]["transfer_env"]) == V0_ENVS
    assert [c["key"] for c in res["info"]["conditions"]["table2"]] == list(seed["table2"])
    evals = json.loads((out / "state.json").read_text())["evals"]
    assert len(evals) == 2 * (1 + 3 + 2)
    for path in evals.values():
        e = json.loads(Path(path).read_text())
        assert e["total_steps"] == 300 and e["steps_run"] == 300
        assert e["machine"] == res["info"]["machine_info"]
    assert res["info"]["machines"] == [{"machine": res["info"]["machine_info"], "results": len(evals)}]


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


def test_every_stage_records_its_cost_and_status_adds_it_up(smoke):
    from jedp.study.status import status_markdown

    out, _ = smoke
    state = json.loads((out / "state.json").read_text())
    assert set(state["cost"]) == set(state["runs"]) | set(state["evals"])
    for key, cost in state["cost"].items():
        assert cost["cpu_s"] > 0 and cost["wall_s"] > 0 and cost["cpus"] >= 1, key
    assert "core-min**" in status_markdown(out).split("## cost")[1]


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
    from jedp.runs import read_episodes
    from jedp.study import KILL_AT_STEP_ENV, steps_trained

    reference, _ = smoke
    n_envs = StudyConfig().n_envs
    train_env, transfer_env = V0_ENVS
    train, evaluation = steps_trained(train_env, 2048, n_envs), 300
    assert steps_trained(transfer_env, 1024, n_envs) > 300  # the fine-tune's first checkpoint comes later
    kill_at = [
        1500,  # PPO-RL training, after its checkpoint at 1024
        train + 1500,  # JEDP-RL training
        2 * train + evaluation + 150,  # the first Table II evaluation (episodes are at most 100 steps)
        2 * train + 5 * evaluation + 300,  # PPO-RL's vessel fine-tune, before its first checkpoint
    ]
    out = tmp_path / "study"
    cmd = reproduce_cmd(out)
    # The numbers compared below do not depend on the videos.
    for k in kill_at:
        killing = no_videos(**{KILL_AT_STEP_ENV: str(k)})
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=900, env=killing)
        assert proc.returncode == -9, f"not killed at {k}: {proc.stderr[-2000:]}"
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=1500, env=no_videos())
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


# ---------------------------------------------------------------------------------------------- the grid
def _grid(methods=("ppo", "jedp"), seeds: int = 1) -> list[Stage]:
    return build_grid(StudyConfig(budget="smoke", seeds=seeds, methods=methods, n_envs=2))


def test_stage_grid_shape():
    """2 methods x 1 seed: 2 trainings, 2 fine-tunes, 12 evaluations, each after what it needs."""
    stages = _grid()
    by_key = {s.key: s for s in stages}
    assert len(by_key) == len(stages)
    assert [s.kind for s in stages].count(TRAIN) == 2
    assert [s.kind for s in stages].count(FINETUNE) == 2
    assert [s.kind for s in stages].count(EVALUATE) == 12
    for s in stages:
        deps = [by_key[d] for d in s.deps]
        if s.kind == TRAIN:
            assert deps == [] and s.params["env_id"] == TRAIN_ENV
        elif s.kind == FINETUNE:
            assert [(d.kind, d.method, d.seed) for d in deps] == [(TRAIN, s.method, s.seed)]
            assert dict(s.inputs) == {"finetune_from": deps[0].key} and s.params["env_id"] == TRANSFER_ENV
        else:
            # Each evaluation depends on exactly the run it evaluates: the fine-tune for "finetuned".
            assert list(s.inputs) == ["run_dir"] and len(deps) == 1
            run = deps[0]
            assert (run.method, run.seed) == (s.method, s.seed)
            assert run.kind == (FINETUNE if s.condition == "finetuned" else TRAIN)
            transfer = s.condition in ("zero_shot", "finetuned")
            assert s.params["env_id"] == (TRANSFER_ENV if transfer else TRAIN_ENV)
            assert s.params["target_list"] == "B" and s.params["seed"] == 1000 + s.seed
    for m in ("ppo", "jedp"):
        conditions = [s.condition for s in stages if s.kind == EVALUATE and s.method == m]
        assert conditions == ["table1", *[c.key for c in TABLE2], "zero_shot", "finetuned"]
    assert all(json.loads(json.dumps(s.to_dict())) == s.to_dict() for s in stages)  # plain data, for a task queue
    assert len(_grid(seeds=3)) == 3 * len(stages)
    assert len(_grid(methods=("jedp",))) == len(stages) // 2


def test_local_executor_runs_stages_in_dependency_order():
    import random

    stages = _grid(seeds=2)
    ran: list[str] = []

    def run_stage(stage, kwargs):
        assert all(d in ran for d in stage.deps), stage.key
        for name, dep in stage.inputs.items():
            assert kwargs[name] == f"out:{dep}"  # a dependency's output fills the input
        assert {k: v for k, v in kwargs.items() if k not in stage.inputs} == dict(stage.params)
        ran.append(stage.key)
        return f"out:{stage.key}"

    shuffled = random.Random(0).sample(stages, len(stages))
    outputs = LocalExecutor().run(shuffled, run_stage)
    assert sorted(ran) == sorted(s.key for s in stages) and outputs == {k: f"out:{k}" for k in ran}
    ran.clear()
    LocalExecutor().run(stages, run_stage)
    assert ran == [s.key for s in stages]  # the grid's own order is kept (the progress bar counts in it)

    a = Stage(TRAIN, "a", {}, inputs={"x": "b"})
    b = Stage(TRAIN, "b", {}, inputs={"x": "a"})
    with pytest.raises(ValueError, match="cycle"):
        dependency_order([a, b])
    with pytest.raises(ValueError, match="unknown"):
        dependency_order([a])


def test_collect_results_schema():
    """Stage outputs land where the report reads them."""
    stages = _grid()

    def fake(stage, kwargs):
        if stage.kind != EVALUATE:
            return f"runs/{stage.key}"
        return {"overall": {"SR": 1.0}, "per_branch": {"upper": {"SR": 1.0}} if "vessel" in stage.key else None}

    results = collect_results(stages, LocalExecutor().run(stages, fake))
    (seed,) = results["seeds"]
    assert seed["runs"] == {
        "ppo": "runs/stomach_ppo_s0",
        "jedp": "runs/stomach_jedp_s0",
        "vessel_ppo": "runs/vessel_finetune_ppo_s0",
        "vessel_jedp": "runs/vessel_finetune_jedp_s0",
    }
    assert set(seed["table1"]) == {"ppo", "jedp"}
    assert list(seed["table2"]) == [c.key for c in TABLE2]
    assert list(seed["vessel"]["ppo"]) == ["zero_shot", "zero_shot_branch", "finetuned", "finetuned_branch"]


def test_study_does_not_import_the_report():
    """Imports run downward: the study never imports jedp.report (the CLI calls the report writer)."""
    code = "import jedp.study, sys; bad = [m for m in sys.modules if m.startswith('jedp.report')]; assert not bad, bad"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr


def test_study_config_validates():
    with pytest.raises(ValueError, match="budget must be one of"):
        StudyConfig(budget="huge")
    with pytest.raises(ValueError, match="seeds must be >= 1"):
        StudyConfig(budget="smoke", seeds=0)
    with pytest.raises(ValueError, match="unknown method"):
        StudyConfig(budget="smoke", methods=("nope",))
    from jedp.methods import METHODS

    # The paper's two methods by default; the baselines join with --methods.
    assert StudyConfig().methods == ("ppo", "jedp") and len(METHODS) > 2
    # The env count is pinned (it changes PPO's rollouts), not the machine's cores, and a folder pins it.
    assert StudyConfig().n_envs == 2 and StudyConfig(n_envs=3).settings()["n_envs"] == 3
    with pytest.raises(ValueError, match="n_envs"):
        StudyConfig(n_envs=0)
    assert StudyConfig(methods=("ppo", "framestack-ppo")).methods == ("ppo", "framestack-ppo")


def test_the_default_study_runs_on_the_v2_anatomies(tmp_path):
    """``jedp reproduce`` without ``--anatomies`` trains in Stomach-v2 and transfers to Vessel-v2.

    PPO-RL only and without videos, to keep the suite short. JEDP-RL's probes inside v2's decisions are tested
    in tests/test_stomach_v2.py, and the v0 smoke study above runs both methods through every stage, with the
    videos."""
    cmd = [sys.executable, "-m", "jedp.cli.main", "reproduce", "--budget", "smoke", "--out", str(tmp_path / "v2")]
    cmd += ["--methods", "ppo"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=1500, env=no_videos())
    assert proc.returncode == 0, proc.stderr[-4000:]
    res = json.loads((tmp_path / "v2" / "results.json").read_text())
    assert (res["info"]["train_env"], res["info"]["transfer_env"]) == (TRAIN_ENV, TRANSFER_ENV)
    assert (TRAIN_ENV, TRANSFER_ENV) == ("JEDP/Stomach-v2", "JEDP/Vessel-v2")
    seed = res["seeds"][0]
    assert 0.0 <= seed["table1"]["ppo"]["SR"] <= 100.0 and seed["table1"]["ppo"]["AE"] > 0
    assert set(seed["vessel"]["ppo"]["finetuned_branch"]) >= {"upper", "lower"}
    assert "JEDP/Stomach-v2" in (tmp_path / "v2" / "report.md").read_text()


def test_sigterm_in_an_evaluation_stops_cleanly_and_keeps_the_session(tmp_path):
    """``kill PID`` during an evaluation, in a process started as in the background (SIGINT ignored): the
    study unwinds, saves ``state.json`` with the stages done so far, and says how to continue."""
    import signal

    from jedp.study import KILL_AT_STEP_ENV, KILL_SIGNAL_ENV, steps_trained

    out = tmp_path / "study"
    trained = steps_trained(V0_ENVS[0], 2048, StudyConfig().n_envs)
    env = no_videos(**{KILL_AT_STEP_ENV: str(trained + 150), KILL_SIGNAL_ENV: "SIGTERM"})
    proc = subprocess.run(
        [*reproduce_cmd(out), "--methods", "ppo"],
        capture_output=True,
        text=True,
        timeout=600,
        env=env,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN),
    )
    assert proc.returncode == 128 + signal.SIGTERM, proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr
    assert proc.stderr.strip().splitlines()[-1] == (
        "jedp reproduce: interrupted: SIGTERM; rerun the same command to continue"
    )
    state = json.loads((out / "state.json").read_text())
    assert list(state["runs"]) == ["stomach_ppo_s0"] and state["evals"] == {}
    assert len(state["timing"]) == 1


def test_controllers_join_the_grid_as_evaluations_without_inputs():
    """``StudyConfig.controllers``: per seed, each controller's Table I, Table II and zero-shot evaluations on
    that seed's sequence, after the methods' stages; nothing trained, and without controllers nothing changes
    (old folders resume: no ``controllers`` setting, the same stages)."""
    from jedp.study import StudyConfig, build_grid

    base = StudyConfig(budget="smoke", seeds=2, methods=("ppo",))
    with_ctrl = StudyConfig(budget="smoke", seeds=2, methods=("ppo",), controllers=("random", "jacobian"))
    plain, stages = build_grid(base), build_grid(with_ctrl)
    assert "controllers" not in base.settings() and with_ctrl.settings()["controllers"] == ["random", "jacobian"]
    ctrl = [s for s in stages if s.method in ("random", "jacobian")]
    assert [s for s in stages if s not in ctrl] == plain
    assert len(ctrl) == 2 * 2 * (1 + len(TABLE2) + 1)
    for s in ctrl:
        assert s.kind == EVALUATE and s.deps == () and s.params["controller"] == s.method
        assert s.params["seed"] == 1000 + s.seed and s.params["target_list"] == "B"
        assert s.params["env_id"] == (TRANSFER_ENV if s.condition == "zero_shot" else TRAIN_ENV)
    assert [s.condition for s in ctrl if s.method == "random" and s.seed == 1] == [
        "table1",
        *[c.key for c in TABLE2],
        "zero_shot",
    ]
    # Each seed's controller stages come after that seed's methods' stages, before the next seed's.
    keys = [s.key for s in stages]
    assert keys.index("table1_random_s0") > keys.index("vessel_finetuned_ppo_s0")
    assert keys.index("table1_random_s0") < keys.index("stomach_ppo_s1")
    with pytest.raises(ValueError, match="unknown controller"):
        StudyConfig(controllers=("nope",))
    with pytest.raises(ValueError, match="distinct"):
        StudyConfig(controllers=("random", "random"))


def test_reproduce_splits_methods_from_controllers(tmp_path):
    proc = subprocess.run(
        [*reproduce_cmd(tmp_path / "s"), "--methods", "random"], capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 2 and "at least one method to train" in proc.stderr
    assert not (tmp_path / "s" / "state.json").exists()


def test_a_study_with_a_controller_reports_it_beside_the_methods(tmp_path):
    """``--methods jedp random``: the controller is evaluated on the seed's sequences (no run folder), gets a
    row in every table, and JEDP-RL is compared with it."""
    out = tmp_path / "study"
    cmd = [*reproduce_cmd(out), "--methods", "jedp", "random"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=900, env=no_videos())
    assert proc.returncode == 0, proc.stderr[-4000:]
    res = json.loads((out / "results.json").read_text())
    (seed,) = res["seeds"]
    assert set(seed["runs"]) == {"jedp", "vessel_jedp"} and res["info"]["controllers"] == ["random"]
    assert set(seed["table1"]) == {"jedp", "random"} and seed["table1"]["random"]["SR"] == 0.0
    assert all(set(seed["table2"][c.key]) == {"jedp", "random"} for c in TABLE2)
    assert list(seed["vessel"]["random"]) == ["zero_shot", "zero_shot_branch"]
    random_eval = json.loads((out / "evals" / "table1_random_s0.json").read_text())
    assert random_eval["controller"] == "random" and random_eval["run_dir"] is None
    lines = (out / "report.md").read_text().splitlines()
    # A row in Table I, each Table II table and the vessel table; a comparison in each but the fine-tuned one.
    assert sum(line.startswith("| controller `random` |") for line in lines) == 1 + len(TABLE2) + 1
    assert sum(" | controller `random` | " in line and not line.startswith("| controller") for line in lines) == (
        1 + len(TABLE2) + 1
    )


def test_the_default_study_is_v2_and_its_quick_budget_is_resized_to_its_episodes():
    import gymnasium as gym

    from jedp.study import ANATOMY_SETS, BUDGETS

    v2 = StudyConfig()
    v1 = StudyConfig(train_env="JEDP/Stomach-v1", transfer_env="JEDP/Vessel-v1")
    assert (v2.train_env, v2.transfer_env) == ANATOMY_SETS["v2"] == ("JEDP/Stomach-v2", "JEDP/Vessel-v2")
    assert v1.steps == BUDGETS["quick"] and StudyConfig(budget="smoke").steps == BUDGETS["smoke"]
    limit = {e: gym.spec(e).max_episode_steps for e in ("JEDP/Stomach-v1", "JEDP/Stomach-v2", "JEDP/Vessel-v2")}
    rollout = 2 * 512  # PPO's n_envs x n_steps (ppo.yml)
    # As many full-length episodes as v1's quick, in whole rollouts.
    episodes_v1 = v1.steps.train_steps / limit["JEDP/Stomach-v1"]
    assert v2.steps.train_steps % rollout == 0
    assert 0 <= v2.steps.train_steps / limit["JEDP/Stomach-v2"] - episodes_v1 < rollout / limit["JEDP/Stomach-v2"]
    assert v2.steps.finetune_steps % rollout == 0 and limit["JEDP/Vessel-v2"] == limit["JEDP/Stomach-v2"]
    assert v2.steps.eval_steps == v1.steps.eval_steps == 10_000  # the paper's sequence
    assert v2.steps.video_steps == limit["JEDP/Stomach-v2"]


def test_a_folder_made_before_v2_became_the_default_resumes_on_its_own_anatomies(tmp_path):
    """Without ``--anatomies`` a new folder gets v2, and an existing one the anatomies it was made with (the
    committed v1 study resumes and re-renders as v1); a request is taken as given (the settings check refuses a
    mismatch when the study starts)."""
    from jedp.study.run import study_anatomies

    assert study_anatomies(None, tmp_path / "new") == "v2"
    v1 = tmp_path / "v1"
    v1.mkdir()
    settings = StudyConfig(train_env="JEDP/Stomach-v1", transfer_env="JEDP/Vessel-v1").settings()
    (v1 / "state.json").write_text(json.dumps({"settings": settings}))
    assert study_anatomies(None, v1) == "v1" and study_anatomies("v0", v1) == "v0"
    committed = Path(__file__).resolve().parents[1] / "docs" / "study_v1"
    assert study_anatomies(None, committed) == "v1"
