"""Phase 2: the training loop, checkpoints, resume, fine-tuning and convergence detection.

A short tier (a few thousand steps): it checks the machinery, not learning quality.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import mujoco
import numpy as np
import pytest
import yaml

from jedp.runs import read_episodes
from jedp.runs.convergence import detect_convergence, smooth
from jedp.runs.machine import machine_info
from jedp.train import TrainConfig, train
from jedp.train.adaptive_kl import AdaptiveKL, policy_entropy
from jedp.train.hyperparams import load_hyperparams

SHORT = 2048


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, Path]:
    out = tmp_path_factory.mktemp("runs")
    return {
        m: train(
            TrainConfig(method=m, steps=SHORT, n_envs=2, out=str(out), checkpoint_every=1024, seed=1),
            progress_bar=False,
            argv=["jedp", "train", "--method", m],
        )
        for m in ("ppo", "jedp")
    }


def test_hyperparams_are_the_papers_network_and_shared():
    hp = load_hyperparams("JEDP/Stomach-v0")
    pk = hp["ppo"]["policy_kwargs"]
    assert pk["net_arch"] == {"pi": [256, 128, 64, 32], "vf": [256, 128, 64, 32]}
    assert pk["activation_fn"].__name__ == "Tanh"
    assert hp["ppo"]["target_kl"] > 0
    assert hp["callbacks"][0][0] == "jedp.train.adaptive_kl.AdaptiveKL"


@pytest.mark.parametrize("method", ["ppo", "jedp"])
def test_run_folder_contents(runs, method):
    run = runs[method]
    assert run.name.startswith(f"JEDP-Stomach-v0__{method}__1__")
    for name in (
        "config.yaml",
        "command.txt",
        "episodes.csv",
        "model.zip",
        "vecnormalize.pkl",
        "convergence.json",
        "summary.json",
    ):
        assert (run / name).exists(), name
    cfg = yaml.safe_load((run / "config.yaml").read_text())
    assert cfg["train"]["method"] == method
    assert cfg["versions"]["mujoco"] == mujoco.__version__
    assert cfg["versions"]["cpu"] == machine_info()["cpu"] and cfg["versions"]["cores"] >= 1
    assert cfg["versions"]["cpu_features"] == machine_info()["cpu_features"]
    assert "train" in (run / "command.txt").read_text()
    summary = json.loads((run / "summary.json").read_text())
    assert summary["num_timesteps"] >= SHORT
    rows = read_episodes(run / "episodes.csv")
    assert len(rows) >= SHORT // 100 - 1  # stomach episodes last at most 100 steps
    steps = [r["step"] for r in rows]
    assert steps == sorted(steps)
    if method == "jedp":
        assert all(r["probe_path_mm"] > 0 for r in rows)
        assert all(r["path_mm"] > r["probe_path_mm"] for r in rows)
    else:
        assert all(r["probe_path_mm"] == 0 for r in rows)
    conv = json.loads((run / "convergence.json").read_text())
    for key in ("episode_reward", "success_rate"):
        assert set(conv[key]) >= {"converged_at_step", "plateau", "band", "window", "definition"}
    ck = json.loads((run / "checkpoints" / "latest.json").read_text())
    assert ck["num_timesteps"] == summary["num_timesteps"]
    tb = list((run / "tb").rglob("events.out.tfevents*"))
    assert tb


def test_kl_target_is_logged_to_tensorboard(runs):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    tb_dir = next((runs["jedp"] / "tb").iterdir())
    acc = EventAccumulator(str(tb_dir))
    acc.Reload()
    assert "train/kl_target" in acc.Tags()["scalars"]
    values = [e.value for e in acc.Scalars("train/kl_target")]
    assert all(0 < v <= 0.03 + 1e-9 for v in values)


def test_adaptive_kl_rule():
    class FakePolicy:
        def __init__(self, log_std):
            import torch

            self.log_std = torch.tensor(log_std)

    class FakeModel:
        target_kl = 0.03
        action_space = type("S", (), {"shape": (5,)})()

    model = FakeModel()
    model.policy = FakePolicy([-0.5] * 5)
    cb = AdaptiveKL(min_ratio=0.2, max_ratio=1.0)
    cb.model = model
    cb._on_training_start()
    assert cb.ratio() == pytest.approx(1.0)
    model.policy = FakePolicy([-0.5 - math.log(2.0)] * 5)  # std halved
    assert cb.ratio() == pytest.approx(0.5)
    assert policy_entropy(model) < cb.h0
    model.policy = FakePolicy([-10.0] * 5)
    assert cb.ratio() == pytest.approx(0.2)  # clipped


def test_convergence_detection_on_a_synthetic_curve():
    steps = np.arange(1, 2001) * 100
    values = np.where(steps < 60_000, -10 + 10 * steps / 60_000, 0.0)
    c = detect_convergence(steps, values, window=10)
    # The band is 10 % of the 10-unit rise, so the curve enters it at -1, i.e. at step 54 000 (+ smoothing).
    assert 54_000 <= c.converged_at_step <= 56_000
    assert c.converged
    rising = detect_convergence(steps, steps.astype(float), window=10)
    assert not rising.converged
    np.testing.assert_allclose(smooth(np.array([1.0, 3.0, 5.0]), 2), [1.0, 2.0, 4.0])


def test_finetune_loads_and_rejects_mismatched_observations(runs, tmp_path):
    def finetune(method: str) -> Path:
        cfg = TrainConfig(
            method=method,
            env_id="JEDP/Vessel-v0",
            steps=512,
            n_envs=1,
            out=str(tmp_path),
            finetune_from=str(runs["ppo"]),
        )
        return train(cfg, progress_bar=False)

    run = finetune("ppo")
    assert json.loads((run / "summary.json").read_text())["num_timesteps"] >= 512
    with pytest.raises(ValueError, match="trained with --method ppo"):
        finetune("jedp")
    from jedp.runs import check_observation_compatible

    with pytest.raises(ValueError, match=r"expects 15-D observations .* gives 90-D"):
        check_observation_compatible((15,), (90,), "somewhere")


def test_same_seed_same_training(tmp_path):
    def params(seed):
        run = train(TrainConfig(method="ppo", steps=512, n_envs=1, out=str(tmp_path), seed=seed), progress_bar=False)
        from stable_baselines3 import PPO

        model = PPO.load(run / "model.zip", device="cpu")
        return np.concatenate([p.detach().numpy().ravel() for p in model.policy.parameters()])

    a, b = params(5), params(5)
    np.testing.assert_array_equal(a, b)
    time.sleep(1.1)  # run folders are named by the second
    assert not np.array_equal(a, params(6))


def test_kill_and_resume_continues_the_curve(tmp_path):
    cmd = [
        sys.executable,
        "-m",
        "jedp.cli.main",
        "train",
        "--method",
        "ppo",
        "--steps",
        "100000",
        "--n-envs",
        "1",
        "--checkpoint-every",
        "1024",
        "--out",
        str(tmp_path),
        "--no-progress",
        "--seed",
        "2",
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.time() + 240
        pointer = None
        while time.time() < deadline:
            found = list(tmp_path.glob("*/checkpoints/latest.json"))
            if found and json.loads(found[0].read_text())["num_timesteps"] >= 2048:
                pointer = found[0]
                break
            time.sleep(0.2)
        assert pointer is not None, "no checkpoint written in time"
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    run = pointer.parent.parent
    assert not (run / "model.zip").exists()
    ck_step = json.loads(pointer.read_text())["num_timesteps"]
    total = ck_step + 2048
    out = subprocess.run(
        [sys.executable, "-m", "jedp.cli.main", "train", "--resume", str(run), "--steps", str(total), "--no-progress"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    assert f"from step {ck_step}" in out.stdout
    summary = json.loads((run / "summary.json").read_text())
    assert summary["num_timesteps"] >= total
    rows = read_episodes(run / "episodes.csv")
    steps = [r["step"] for r in rows]
    assert steps == sorted(steps)
    eps = [r["episode"] for r in rows]
    assert eps == list(range(1, len(eps) + 1))  # no lost or duplicated episode numbers
    assert any(s > ck_step for s in steps) and any(s <= ck_step for s in steps)
    assert len(list((run / "tb").iterdir())) == 1  # the same TensorBoard curve continues


# ---------------------------------------------------------------- vectorized envs
@pytest.mark.parametrize("method", ["ppo", "jedp"])
def test_thread_vec_env_matches_the_sequential_one(method):
    """Envs stepped in threads (and in SB3's subprocesses) give exactly what DummyVecEnv gives, across an
    episode's end and reset."""
    from jedp.train.runner import make_vec_env

    n_steps = 110 if method == "ppo" else 104  # past the 100-step time limit
    results = {}
    for kind in ("dummy", "thread", "subproc"):
        venv = make_vec_env(TrainConfig(method=method, n_envs=3, vec_env=kind, seed=5))
        rng = np.random.default_rng(0)
        trace = [venv.reset()]
        dones = []
        for _ in range(n_steps):
            obs, reward, done, infos = venv.step(rng.uniform(-0.4, 0.4, (3, 5)).astype(np.float32))
            trace += [obs, reward]
            dones.append(done)
            for info in infos:
                if "terminal_observation" in info:
                    trace.append(info["terminal_observation"])
        venv.close()
        results[kind] = (trace, np.array(dones))
    assert results["dummy"][1].any(), "the run should cross an episode end"
    for kind in ("thread", "subproc"):
        for a, b in zip(results["dummy"][0], results[kind][0], strict=True):
            assert np.asarray(a).dtype == np.asarray(b).dtype  # rewards too: float32 (SubprocVecEnv32)
            np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(results["dummy"][1], results[kind][1])


@pytest.mark.parametrize("bad_env", [0, 1], ids=["first-env", "last-env"])
def test_thread_vec_env_raises_what_a_step_raises(bad_env):
    """A failing step raises from ``step`` whichever thread ran it (the calling thread or a pool thread,
    whichever took that env), and the env stays usable after a reset."""
    from jedp.train.runner import make_vec_env

    venv = make_vec_env(TrainConfig(method="ppo", n_envs=2, vec_env="thread"))
    venv.reset()
    bad = np.zeros((2, 5), np.float32)
    bad[bad_env, 0] = np.nan
    with pytest.raises(ValueError, match="finite"):
        venv.step(bad)
    venv.reset()
    obs, *_ = venv.step(np.zeros((2, 5), np.float32))
    assert np.isfinite(obs).all()
    venv.close()


def test_invalid_vec_env_is_rejected():
    with pytest.raises(ValueError, match="vec_env"):
        TrainConfig(vec_env="mpi")


@pytest.mark.parametrize("method", ["ppo", "jedp"])
def test_lockstep_training_on_subprocess_workers_equals_the_threaded_one(tmp_path, method):
    """The same seed trains the same policy and episode curve on worker processes as on threads."""
    from test_resume import episode_rows

    runs = {
        kind: train(
            TrainConfig(method=method, steps=1024, n_envs=2, vec_env=kind, out=str(tmp_path / kind), seed=2),
            progress_bar=False,
        )
        for kind in ("thread", "subproc")
    }

    def params(run):
        from stable_baselines3 import PPO

        model = PPO.load(run / "model.zip", device="cpu")
        return np.concatenate([p.detach().numpy().ravel() for p in model.policy.parameters()])

    np.testing.assert_array_equal(params(runs["thread"]), params(runs["subproc"]))
    assert episode_rows(runs["thread"]) == episode_rows(runs["subproc"])


def test_subprocess_vec_env_still_trains(tmp_path):
    """SB3's SubprocVecEnv stays available (``--vec-env subproc``) and yields a complete run."""
    run = train(
        TrainConfig(method="ppo", steps=512, n_envs=2, vec_env="subproc", out=str(tmp_path), seed=0),
        progress_bar=False,
    )
    assert json.loads((run / "summary.json").read_text())["num_timesteps"] >= 512
    assert yaml.safe_load((run / "config.yaml").read_text())["train"]["vec_env"] == "subproc"
