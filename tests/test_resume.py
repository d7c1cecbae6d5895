"""Nothing lost: a killed training resumes bit for bit, SIGTERM checkpoints, a fine-tune killed early restarts.

Each test compares an interrupted run with an uninterrupted one of the same seed: same policy parameters,
same episode rows (wall time aside), and TensorBoard holds every step once.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from jedp.runs import EPISODE_FIELDS, read_episodes
from jedp.train import TrainConfig, train
from jedp.train.callbacks import EpisodeLog

JEDP = [sys.executable, "-m", "jedp.cli.main"]


def params(run: Path) -> np.ndarray:
    from stable_baselines3 import PPO

    model = PPO.load(run / "model.zip", device="cpu")
    return np.concatenate([p.detach().numpy().ravel() for p in model.policy.parameters()])


def episode_rows(run: Path) -> list[dict[str, float]]:
    """The episode curve without its wall-clock column."""
    return [{k: v for k, v in r.items() if k != "wall_s"} for r in read_episodes(run / "episodes.csv")]


def tensorboard_steps(run: Path) -> dict[str, list[int]]:
    """Every scalar tag's logged steps, duplicates included (read from the raw event files)."""
    from tensorboard.backend.event_processing.event_file_loader import EventFileLoader

    steps: dict[str, list[int]] = {}
    for path in sorted((run / "tb").glob("**/events.out.tfevents.*")):
        for event in EventFileLoader(str(path)).Load():
            for value in event.summary.value:
                steps.setdefault(value.tag, []).append(event.step)
    return steps


def start_training(out: Path, *extra: str) -> subprocess.Popen:
    cmd = [*JEDP, "train", "--out", str(out), "--no-progress", "--n-envs", "1", "--seed", "4", *extra]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)


def wait_for(predicate, timeout: float = 240.0):
    deadline = time.time() + timeout
    while time.time() < deadline:
        found = predicate()
        if found:
            return found
        time.sleep(0.1)
    raise AssertionError("timed out waiting")


def checkpoint_at_least(out: Path, step: int):
    def found():
        for pointer in out.glob("*/checkpoints/latest.json"):
            if json.loads(pointer.read_text())["num_timesteps"] >= step:
                return pointer.parent.parent
        return None

    return found


def uninterrupted(tmp_path: Path, total: int, *extra: str) -> Path:
    out = tmp_path / "uninterrupted"
    proc = start_training(out, "--steps", str(total), *extra)
    _, err = proc.communicate(timeout=600)
    assert proc.returncode == 0, err[-2000:]
    (run,) = out.iterdir()
    return run


def resume(run: Path, total: int) -> subprocess.CompletedProcess:
    cmd = [*JEDP, "train", "--resume", str(run), "--steps", str(total), "--no-progress"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return proc


@pytest.mark.parametrize("method", ["ppo", "jedp"])
def test_sigkilled_training_resumes_bit_for_bit(tmp_path, method):
    total = 2048
    common = ("--method", method, "--checkpoint-every", "512")
    proc = start_training(tmp_path / "killed", "--steps", str(total), *common)
    try:
        run = wait_for(checkpoint_at_least(tmp_path / "killed", 1024))
        # Let it run past the checkpoint, so that rows and TensorBoard records exist that the resume must drop.
        wait_for(lambda: any(r["step"] > 1024 for r in read_episodes(run / "episodes.csv")) or None)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
    step = json.loads((run / "checkpoints" / "latest.json").read_text())["num_timesteps"]
    assert step < total and not (run / "model.zip").exists()
    wall_before = json.loads((run / "checkpoints" / "latest.json").read_text())["wall_s"]

    out = resume(run, total).stdout
    assert f"from step {step} (exact" in out

    reference = uninterrupted(tmp_path, total, *common)
    np.testing.assert_array_equal(params(run), params(reference))
    assert episode_rows(run) == episode_rows(reference)
    eps = [r["episode"] for r in read_episodes(run / "episodes.csv")]
    assert eps == list(range(1, len(eps) + 1))
    for tag, steps in tensorboard_steps(run).items():
        assert len(steps) == len(set(steps)), f"{tag} logged twice at some step"
    assert tensorboard_steps(run).keys() == tensorboard_steps(reference).keys()
    # The wall time accumulates over both sessions.
    walls = [r["wall_s"] for r in read_episodes(run / "episodes.csv")]
    assert walls == sorted(walls)
    assert json.loads((run / "summary.json").read_text())["wall_s_total"] >= wall_before


@pytest.mark.parametrize("envs", [(), ("--n-envs", "2", "--vec-env", "subproc")], ids=["one-env", "subproc"])
def test_sigterm_checkpoints_after_the_update_and_exits_cleanly(tmp_path, envs):
    """SIGTERM to the whole process group (what a terminal's Ctrl-C or ``kill -- -PGID`` does): subprocess env
    workers ignore it, so the training can still take their envs' states into the checkpoint."""
    proc = start_training(tmp_path, "--method", "ppo", "--steps", "100000", "--checkpoint-every", "100000", *envs)
    run = wait_for(lambda: next((p.parent for p in tmp_path.glob("*/episodes.csv") if read_episodes(p)), None))
    os.killpg(proc.pid, signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 128 + signal.SIGTERM, err[-2000:]
    assert "Traceback" not in err
    last = err.strip().splitlines()[-1]
    assert last.startswith("jedp train: interrupted: SIGTERM: checkpoint saved at step ")
    assert f"--resume {run}" in last
    meta = json.loads((run / "checkpoints" / "latest.json").read_text())
    # Taken between rollouts: a whole number of rollouts (n_steps 512 x 1 or 2 envs), none of them lost.
    assert meta["num_timesteps"] > 0 and meta["num_timesteps"] % 512 == 0 and meta["exact"]
    assert max(r["step"] for r in read_episodes(run / "episodes.csv")) <= meta["num_timesteps"]
    assert f"checkpoint saved at step {meta['num_timesteps']} " in last


def test_finetune_killed_before_its_first_checkpoint_starts_again(tmp_path):
    src = train(TrainConfig(method="ppo", steps=512, n_envs=1, out=str(tmp_path / "src"), seed=4), progress_bar=False)
    common = ("--method", "ppo", "--env", "JEDP/Vessel-v0", "--finetune", str(src), "--checkpoint-every", "4096")
    proc = start_training(tmp_path / "killed", "--steps", "1024", *common)
    try:
        run = wait_for(lambda: next((p.parent for p in (tmp_path / "killed").glob("*/config.yaml")), None))
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
    assert not (run / "checkpoints" / "latest.json").exists()
    # What a killed session may leave: an episodes.csv without a header.
    (run / "episodes.csv").write_text("")
    out = resume(run, 1024).stdout
    assert "no checkpoint yet" in out
    reference = uninterrupted(tmp_path, 1024, *common)
    np.testing.assert_array_equal(params(run), params(reference))
    assert episode_rows(run) == episode_rows(reference)


def test_time_based_checkpoints(tmp_path):
    cfg = TrainConfig(
        method="ppo", steps=1024, n_envs=1, out=str(tmp_path), checkpoint_every=10**9, checkpoint_every_s=1e-6
    )
    run = train(cfg, progress_bar=False)
    # The step rule never fires at 1e9; the clock rule checkpoints at the rollout boundary.
    assert (run / "checkpoints" / "ckpt_0000000512").is_dir()


def test_episode_log_writes_a_header_into_an_empty_file(tmp_path):
    path = tmp_path / "episodes.csv"
    path.write_text("")
    log = EpisodeLog(path)
    log._on_training_start()
    log._on_training_end()
    assert path.read_text().strip() == ",".join(EPISODE_FIELDS)
