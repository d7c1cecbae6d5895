"""``jedp reproduce --executor ray``: the same study as the local executor, its artifacts sent back to --out.

The fast tests drive the scheduler with a stand-in for Ray (no cluster); the smoke study runs once locally
and once on a 2-CPU local Ray cluster (killed once mid-training, then resumed) and compares the two.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import yaml

from jedp.study import (
    EVALUATE,
    KILL_AT_STEP_ENV,
    KILL_WORKER_ENV,
    V0_ENVS,
    Stage,
    Study,
    StudyConfig,
    build_grid,
    steps_trained,
)
from jedp.study.executor import critical_path
from jedp.study.ray_executor import RunFiles, _Driver, relocate_run
from jedp.study.runner import StageRunner

SEEDS, METHODS = 2, ("ppo",)
STUDY_ARGS = ["--budget", "smoke", "--anatomies", "v0", "--seeds", str(SEEDS), "--methods", *METHODS]
# The driver of the Ray runs: a fresh 2-CPU local instance (address 'local': never a cluster that `ray start`
# left running on this machine), then the CLI (which uses the initialised Ray).
RAY_DRIVER = (
    "import sys, ray; ray.init(address='local', num_cpus=2, include_dashboard=False); from jedp.cli.main import main; "
    "sys.exit(main(sys.argv[1:]))"
)


# ---------------------------------------------------------------------------------------------- artifacts
def test_run_files_round_trip_mirrors_the_folder(tmp_path):
    src = tmp_path / "worker" / "runs" / "JEDP-Stomach-v0__ppo__0__1"
    for rel, data in {
        "config.yaml": b"c",
        "checkpoints/latest.json": b"{}",
        "checkpoints/ckpt_1/model.zip": b"m1",
        "tb/ppo_1/events": b"e",
        "checkpoints/.tmp_2_99/model.zip": b"half-written",  # a checkpoint being written: never shipped
    }.items():
        (src / rel).parent.mkdir(parents=True, exist_ok=True)
        (src / rel).write_bytes(data)
    files = RunFiles.pack(src)
    assert set(files.files) == {
        "config.yaml",
        "checkpoints/latest.json",
        "checkpoints/ckpt_1/model.zip",
        "tb/ppo_1/events",
    }
    assert set(RunFiles.pack(src, skip=("checkpoints", "tb")).files) == {"config.yaml"}

    dst = files.unpack(tmp_path / "driver" / "runs")
    assert dst.name == src.name and RunFiles.pack(dst) == files
    # A later snapshot: the old checkpoint is gone on the worker, so it goes on the driver too.
    newer = RunFiles(files.name, {**files.files, "checkpoints/ckpt_2/model.zip": b"m2"})
    del newer.files["checkpoints/ckpt_1/model.zip"]
    newer.unpack(tmp_path / "driver" / "runs")
    assert RunFiles.pack(dst) == newer and not (dst / "checkpoints" / "ckpt_1").exists()

    for bad in ("../escape", "/abs", "a/../../b"):
        with pytest.raises(ValueError, match="not a relative path"):
            RunFiles("run", {bad: b""})
    with pytest.raises(ValueError, match="plain folder name"):
        RunFiles("..", {})


def test_relocate_run_points_the_config_at_this_machine(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    raw = {"train": {"method": "ppo", "out": "/tmp/worker/runs", "finetune_from": "/tmp/worker/inputs/x"}}
    (run / "config.yaml").write_text(yaml.safe_dump(raw, sort_keys=False))
    relocate_run(run, tmp_path / "runs", "/data/study/runs/x")
    train = yaml.safe_load((run / "config.yaml").read_text())["train"]
    assert train == {"method": "ppo", "out": str(tmp_path / "runs"), "finetune_from": "/data/study/runs/x"}


# ---------------------------------------------------------------------------------------------- the scheduler
class _RayError(Exception):
    pass


class _RayTaskError(_RayError):
    def __init__(self, cause: Exception) -> None:
        super().__init__(str(cause))
        self.cause = cause


class FakeRay:
    """Just enough of Ray for the driver: a task's messages come out as it is waited on, the newest task first
    (so stages finish out of grid order). ``lose``: stages whose first attempt dies; ``fail``: stages that raise."""

    class exceptions:  # as ``ray.exceptions``
        RayError = _RayError
        RayTaskError = _RayTaskError

    def __init__(self, lose: set[str] = frozenset(), fail: set[str] = frozenset()) -> None:
        self.lose, self.fail = set(lose), set(fail)
        self.submitted: list[dict[str, Any]] = []
        self.finished: set[str] = set()
        self.in_flight_max = 0
        self.cpus_in_flight: dict[str, int] = {}
        self.cpus_max = 0

    # the API the driver uses
    def remote(self, fn):
        return _Function(self)

    def put(self, value):
        return value

    def nodes(self):
        return [{"Alive": True, "Resources": {"CPU": 2.0}}]

    def cluster_resources(self):
        return {"CPU": 2.0}

    def cancel(self, gen, force=False):
        pass

    def wait(self, gens, num_returns=1, timeout=None):
        self.in_flight_max = max(self.in_flight_max, len(gens))
        return [gens[-1]], list(gens[:-1])

    def get(self, ref):
        if isinstance(ref, Exception):
            raise ref
        return ref

    def submit(self, options: dict[str, Any], stage: Stage, partial: RunFiles | None, argv, *inputs: RunFiles):
        assert all(d in self.finished for d in stage.deps), f"{stage.key} submitted before {stage.deps}"
        self.submitted.append({"key": stage.key, "partial": partial, "inputs": inputs, **options})
        self.cpus_in_flight[stage.key] = options["num_cpus"]
        self.cpus_max = max(self.cpus_max, sum(self.cpus_in_flight.values()))
        return self._released(stage.key, self._messages(stage, partial, inputs))

    def _released(self, key: str, messages: Iterator[Any]) -> Iterator[Any]:
        """The task's messages; its CPUs are free once its last message (a result or an error) is taken."""
        for message in messages:
            if isinstance(message, Exception) or message[0] == "result":
                self.cpus_in_flight.pop(key, None)
            yield message

    def _messages(self, stage: Stage, partial: RunFiles | None, inputs) -> Iterator[Any]:
        attempt = sum(s["key"] == stage.key for s in self.submitted)
        if stage.kind == EVALUATE:
            if "controller" in stage.params:
                assert inputs == ()  # a controller's evaluation reads no run
            else:
                (run,) = inputs  # the run folder it evaluates, without checkpoints
                assert "model.zip" in run.files and "checkpoints/latest.json" not in run.files
            yield ("steps", stage.steps)
            if stage.key in self.fail:
                yield _RayTaskError(ValueError(f"{stage.key} failed"))
            run_dir = None if "controller" in stage.params else "/worker/tmp/run"
            body = {"run_dir": run_dir, "overall": {"SR": 50.0}, "per_branch": None}
            self.finished.add(stage.key)
            yield ("cost", {"wall_s": 2.0, "cpu_s": 1.0, "cpus": 2})
            yield ("result", json.dumps(body).encode())
            return
        name = partial.name if partial is not None else f"{stage.key}__run"
        source = "/worker/tmp/inputs/src" if stage.inputs else None
        config = yaml.safe_dump({"train": {"out": "/worker/tmp/runs", "finetune_from": source}}, sort_keys=False)
        half = {"config.yaml": config.encode(), "checkpoints/latest.json": b"1", "checkpoints/ckpt_1/model.zip": b"1"}
        yield ("run", RunFiles(name, half))
        yield ("steps", stage.steps // 2)
        if stage.key in self.lose and attempt == 1:
            yield _RayError("worker died")
        yield ("steps", stage.steps - stage.steps // 2)
        done = {
            "config.yaml": config.encode(),
            "checkpoints/latest.json": b"2",
            "checkpoints/ckpt_2/model.zip": b"2",
            "tb/events": b"tb",
            "model.zip": b"final",
            "summary.json": json.dumps({"num_timesteps": stage.steps}).encode(),  # PPO ends on a rollout
        }
        self.finished.add(stage.key)
        yield ("cost", {"wall_s": 2.0, "cpu_s": 3.0, "cpus": 2})
        yield ("result", RunFiles(name, done))


class _Function:
    """``ray.remote(fn)``: ``.options(...).remote(*args)`` submits."""

    def __init__(self, ray: FakeRay, options: dict[str, Any] | None = None) -> None:
        self.ray, self.opts = ray, options or {}

    def options(self, **options: Any) -> _Function:
        return _Function(self.ray, options)

    def remote(self, *args: Any) -> Iterator[Any]:
        return self.ray.submit(self.opts, *args)


class FakeProgress:
    def __init__(self) -> None:
        self.argv, self.steps, self.label = ["jedp", "reproduce"], 0, ""

    def stage(self, name: str) -> None:
        self.label = name

    def advance_steps(self, n: int = 1) -> None:
        self.steps += n


def _drive(out: Path, ray: FakeRay, config: StudyConfig) -> tuple[dict[str, Any], FakeProgress, list[Stage]]:
    stages = build_grid(config)
    progress = FakeProgress()
    runner = StageRunner(Study(out, config.settings()), progress)
    return _Driver(ray, runner, stages, max_attempts=2, poll_s=0.0).run(), progress, stages


def test_driver_runs_the_dag_and_writes_artifacts_like_the_local_executor(tmp_path):
    config = StudyConfig(budget="smoke", seeds=2, methods=("ppo",), controllers=("random",), n_envs=4)
    out = tmp_path / "study"
    ray = FakeRay(lose={"stomach_ppo_s1"})
    outputs, progress, stages = _drive(out, ray, config)

    by_key = {s.key: s for s in stages}
    assert list(outputs) == [s.key for s in stages]
    assert ray.in_flight_max > 1  # independent stages run side by side
    # Every stage once, after its dependencies (FakeRay checks); the lost training once more.
    assert sorted(s["key"] for s in ray.submitted) == sorted([*by_key, "stomach_ppo_s1"])
    for s in ray.submitted:
        stage = by_key[s["key"]]
        assert s["num_cpus"] == (1 if stage.kind == EVALUATE else 2)  # n_envs 4, capped at the node's 2 CPUs
        assert s["num_returns"] == "streaming" and s["max_retries"] == 0
    retried = [s for s in ray.submitted if s["key"] == "stomach_ppo_s1"]
    assert retried[0]["partial"] is None and retried[1]["partial"].files["checkpoints/latest.json"] == b"1"
    assert progress.steps == sum(s.steps for s in stages)  # the retry's repeated steps are not counted twice

    state = json.loads((out / "state.json").read_text())
    assert set(state["runs"]) == {s.key for s in stages if s.kind != EVALUATE}
    assert set(state["evals"]) == {s.key for s in stages if s.kind == EVALUATE}
    # What each worker measured is recorded by the driver.
    assert state["cost"] == {
        s.key: {"wall_s": 2.0, "cpu_s": 1.0 if s.kind == EVALUATE else 3.0, "cpus": 2} for s in stages
    }
    for key, run in state["runs"].items():
        run = Path(run)
        assert run.parent == out / "runs" and outputs[key] == str(run)
        assert RunFiles.pack(run).files.keys() == {
            "config.yaml",
            "checkpoints/latest.json",
            "checkpoints/ckpt_2/model.zip",
            "tb/events",
            "model.zip",
            "summary.json",
        }
        train = yaml.safe_load((run / "config.yaml").read_text())["train"]
        assert train["out"] == str(out / "runs")
        source = by_key[key].inputs.get("finetune_from")
        assert train["finetune_from"] == (state["runs"][source] if source else None)
    for key, path in state["evals"].items():
        assert Path(path) == out / "evals" / f"{key}.json"
        evaluated = by_key[key].inputs.get("run_dir")  # a controller's evaluation has none, and keeps None
        assert json.loads(Path(path).read_text())["run_dir"] == (state["runs"][evaluated] if evaluated else None)

    # Run again: everything is recorded as done, so nothing is submitted and the bar is full at once.
    again = FakeRay()
    outputs2, progress2, _ = _drive(out, again, config)
    assert again.submitted == [] and progress2.steps == progress.steps
    for key, value in outputs.items():
        assert outputs2[key] == (
            value if isinstance(value, str) else {k: v for k, v in value.items() if k != "json_path"}
        )


def test_driver_resumes_a_half_done_run_and_fails_like_a_stage(tmp_path):
    config = StudyConfig(budget="smoke", seeds=1, methods=("ppo",), n_envs=2)
    out = tmp_path / "study"
    # A training the local executor (or a killed driver) left half done: its folder is shipped to the task.
    half = out / "runs" / "JEDP-Stomach-v0__ppo__0__7"
    (half / "checkpoints").mkdir(parents=True)
    (half / "config.yaml").write_text("train: {out: x, finetune_from: null}\n")
    (half / "checkpoints" / "latest.json").write_text("{}")
    study = Study(out, config.settings())
    study.state["runs"]["stomach_ppo_s0"] = str(half)
    study.save()

    ray = FakeRay(fail={"table1_ppo_s0"})
    with pytest.raises(ValueError, match="table1_ppo_s0 failed"):
        _drive(out, ray, config)
    first = ray.submitted[0]
    assert first["key"] == "stomach_ppo_s0" and first["partial"].name == half.name
    assert set(first["partial"].files) == {"config.yaml", "checkpoints/latest.json"}
    state = json.loads((out / "state.json").read_text())
    assert state["runs"]["stomach_ppo_s0"] == str(half) and (half / "model.zip").exists()  # continued in place
    assert "table1_ppo_s0" not in state["evals"]


def test_driver_starts_the_longest_chain_first_and_asks_for_no_more_cpus_than_there_are(tmp_path):
    config = StudyConfig(budget="smoke", seeds=2, methods=("ppo", "jedp"), controllers=("random",), n_envs=2)
    stages = build_grid(config)
    path = critical_path(stages)
    # JEDP-RL's steps cost 3 plain ones (5 probes and the return move): its chain is 3 times PPO-RL's.
    assert path["stomach_jedp_s0"] == pytest.approx(3 * path["stomach_ppo_s0"])
    by_key = {s.key: s for s in stages}
    train, finetune = by_key["stomach_ppo_s0"], by_key["vessel_finetune_ppo_s0"]
    # A training's chain runs through its fine-tune and that run's evaluation; a controller's evaluation is alone.
    assert path["stomach_ppo_s0"] == train.steps + finetune.steps + by_key["vessel_finetuned_ppo_s0"].steps
    assert path["table1_random_s0"] == by_key["table1_random_s0"].steps

    ray = FakeRay()  # 2 CPUs: one 2-env training at a time, or two evaluations
    outputs, _, _ = _drive(tmp_path / "study", ray, config)
    assert list(outputs) == [s.key for s in stages]
    order = [s["key"] for s in ray.submitted]
    # The longest chains first, in grid order among equals, and the controllers (ready from the start) last.
    assert order[:4] == ["stomach_jedp_s0", "stomach_jedp_s1", "vessel_finetune_jedp_s0", "vessel_finetune_jedp_s1"]
    assert order.index("vessel_finetune_ppo_s1") < order.index("table1_random_s0")
    assert ray.cpus_max == 2


def test_every_run_message_saves_the_session_time(tmp_path, monkeypatch):
    """A checkpoint or the end of a run already recorded still saves ``state.json``, so a killed driver keeps the
    session's time up to its last message (before, only stages new to ``state.json`` saved)."""
    config = StudyConfig(budget="smoke", seeds=1, methods=("ppo",), n_envs=2)
    stages = build_grid(config)
    runner = StageRunner(Study(tmp_path / "study", config.settings()), FakeProgress())
    driver = _Driver(FakeRay(), runner, stages, max_attempts=1, poll_s=0.0)
    config_yaml = yaml.safe_dump({"train": {"out": "/worker/tmp/runs", "finetune_from": None}}).encode()
    saves: list[int] = []
    save = Study.save
    monkeypatch.setattr(Study, "save", lambda self: (saves.append(1), save(self)))
    for _ in range(3):  # the first recording, then two checkpoints of the same run folder
        driver.write_run(stages[0], RunFiles("JEDP-Stomach-v0__ppo__0__1", {"config.yaml": config_yaml}))
    assert len(saves) == 3


def test_missing_ray_says_how_to_install_it(tmp_path, monkeypatch, capsys):
    from jedp.cli.main import main

    monkeypatch.setitem(sys.modules, "ray", None)  # import ray -> ImportError
    out = tmp_path / "study"
    assert main(["reproduce", *STUDY_ARGS, "--out", str(out), "--executor", "ray"]) == 2
    assert 'pip install -e ".[ray]"' in capsys.readouterr().err
    assert not out.exists()  # refused before any work
    assert main(["reproduce", *STUDY_ARGS, "--out", str(out), "--address", "head:6379"]) == 2
    assert "--address is for --executor ray" in capsys.readouterr().err


# ---------------------------------------------------------------------------------------------- the smoke study
def _reproduce(out: Path, executor: str, **env: str) -> subprocess.CompletedProcess:
    args = ["reproduce", *STUDY_ARGS, "--out", str(out), "--executor", executor]
    driver = ["-c", RAY_DRIVER] if executor == "ray" else ["-m", "jedp.cli.main"]
    cmd = [sys.executable, *driver, *args]
    # No videos (MUJOCO_GL=disable: the report skips them): rendering is most of the report's time, and the
    # executor has nothing to do with it.
    env = {**os.environ, "MUJOCO_GL": "disable", **env}
    return subprocess.run(cmd, capture_output=True, text=True, timeout=900, env=env)


@pytest.fixture(scope="module")
def studies(tmp_path_factory) -> dict[str, Any]:
    """The smoke study locally, and on Ray killed once inside a training (after its first checkpoint) and
    run again to the end."""
    pytest.importorskip("ray")
    root = tmp_path_factory.mktemp("ray_study")
    t0 = time.time()
    local = _reproduce(root / "local", "local")
    assert local.returncode == 0, local.stderr[-4000:]
    t_local = time.time() - t0

    n_envs = StudyConfig().n_envs
    first_ckpt, trained = steps_trained(V0_ENVS[0], 1024, n_envs), steps_trained(V0_ENVS[0], 2048, n_envs)
    assert first_ckpt < trained  # a training checkpoints before it ends
    killed = _reproduce(root / "ray", "ray", **{KILL_AT_STEP_ENV: str((first_ckpt + trained) // 2)})
    assert killed.returncode == -9, killed.stderr[-4000:]
    at_kill = json.loads((root / "ray" / "state.json").read_text())["runs"]
    t_kill = time.time() - t0 - t_local
    # The rerun also loses a worker: the Ray worker of the first stage to pass 1,200 steps of its attempt (the
    # resumed training, past its checkpoint) SIGKILLs itself; the driver resubmits the stage and goes on.
    marker = root / "worker_killed"
    resumed = _reproduce(root / "ray", "ray", **{KILL_WORKER_ENV: f"{first_ckpt + 176}:{marker}"})
    assert resumed.returncode == 0, resumed.stderr[-4000:]
    print(f"local {t_local:.0f} s, Ray killed {t_kill:.0f} s, Ray resumed {time.time() - t0 - t_local - t_kill:.0f} s")
    return {
        "local": root / "local",
        "ray": root / "ray",
        "at_kill": at_kill,
        "resumed": resumed,
        "first": first_ckpt,
        "worker_killed": marker,
    }


def _same(a: Any, b: Any) -> bool:
    """Equal as JSON (NaN equals NaN, as the files hold it)."""
    return json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)


def test_ray_study_gives_the_local_results(studies):
    def comparable(out: Path) -> dict:
        res = json.loads((out / "results.json").read_text())
        for seed in res["seeds"]:
            seed.pop("runs")  # run folders: other paths
        for k in ("wall_s_total", "command"):
            res["info"].pop(k)
        return res

    local, ray = comparable(studies["local"]), comparable(studies["ray"])
    assert len(local["seeds"]) == SEEDS
    assert _same(local, ray)


def test_ray_study_folder_holds_every_stage(studies):
    from jedp.runs import read_episodes

    out, ref = studies["ray"], studies["local"]
    stages = build_grid(
        StudyConfig(budget="smoke", seeds=SEEDS, methods=METHODS, train_env=V0_ENVS[0], transfer_env=V0_ENVS[1])
    )
    state, ref_state = (json.loads((d / "state.json").read_text()) for d in (out, ref))
    assert set(state["runs"]) == {s.key for s in stages if s.kind != EVALUATE} == set(ref_state["runs"])
    assert set(state["evals"]) == {s.key for s in stages if s.kind == EVALUATE} == set(ref_state["evals"])
    # Every stage's cost came back from its worker (the killed training's from the session that finished it).
    assert set(state["cost"]) == {s.key for s in stages} == set(ref_state["cost"])
    assert all(c["cpu_s"] > 0 and c["wall_s"] > 0 for c in state["cost"].values())
    by_key = {s.key: s for s in stages}
    for key, run in state["runs"].items():
        run = Path(run)
        assert run.parent == out / "runs"
        for name in ("config.yaml", "model.zip", "vecnormalize.pkl", "summary.json", "episodes.csv", "checkpoints"):
            assert (run / name).exists(), (key, name)
        train = yaml.safe_load((run / "config.yaml").read_text())["train"]
        source = by_key[key].inputs.get("finetune_from")
        assert train["out"] == str(out / "runs")
        assert train["finetune_from"] == (state["runs"][source] if source else None)
        rows, ref_rows = (
            [{k: v for k, v in r.items() if k != "wall_s"} for r in read_episodes(Path(d) / "episodes.csv")]
            for d in (run, ref_state["runs"][key])
        )
        assert rows == ref_rows, key  # the same training, with no lost or repeated episode across the kill
    for key, path in state["evals"].items():
        assert Path(path) == out / "evals" / f"{key}.json"
        ours, theirs = (json.loads(Path(p).read_text()) for p in (path, ref_state["evals"][key]))
        evaluated = by_key[key].inputs.get("run_dir")  # none for a controller
        assert ours["run_dir"] == (state["runs"][evaluated] if evaluated else None)
        for e in (ours, theirs):
            del e["run_dir"], e["code_version"]  # paths; and a commit between the runs changes the version
        assert _same(ours, theirs), key


def test_killed_ray_study_resumed_from_the_checkpoint_it_streamed_back(studies):
    """The driver held the killed training's checkpoint, so the rerun continued that run folder from it."""
    at_kill = studies["at_kill"]
    checkpointed = {k: r for k, r in at_kill.items() if (Path(r) / "checkpoints" / "latest.json").exists()}
    assert checkpointed, at_kill
    runs = json.loads((studies["ray"] / "state.json").read_text())["runs"]
    assert all(runs[k] == r for k, r in checkpointed.items())  # the same folders, not new runs
    log = studies["resumed"].stdout + studies["resumed"].stderr
    assert f"from step {studies['first']} (exact" in log, log[-3000:]


def test_a_sigkilled_worker_is_resubmitted_and_the_study_finishes_with_the_local_results(studies):
    """A stage's worker process (not the driver) died by SIGKILL in the rerun: the driver resubmitted the stage
    from its last streamed checkpoint, finished the session (exit 0), and the results equal the local study's
    (``test_ray_study_gives_the_local_results``)."""
    marker = studies["worker_killed"]
    assert marker.exists(), "no worker was killed"
    assert int(marker.read_text()) > 0  # the killed worker's pid; the driver itself exited 0
    log = studies["resumed"].stdout + studies["resumed"].stderr
    assert "lost (" in log and "resubmitting it" in log, log[-3000:]
