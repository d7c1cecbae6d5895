"""The learning baselines: FrameStack-PPO (the last 4 observations stacked) and Recurrent-PPO (an LSTM policy).

Each trains, checkpoints, resumes bit for bit after a SIGKILL, and its finished run evaluates; neither joins
the default study. Tiny trainings (a few thousand steps) with rollouts shortened to 256 steps per env.
"""

from __future__ import annotations

import json
import os
import signal
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import yaml

from jedp.evaluate.evaluate import TrainedPolicy, evaluate_run, make_eval_env
from jedp.evaluate.rollout import run_episode
from jedp.methods import METHODS, get_method
from jedp.methods.framestack import StackedObservations
from jedp.runs import TrainConfig, load_model, read_episodes
from jedp.runs.folder import check_finetune_compatible
from jedp.train import make_env, train
from jedp.train.hyperparams import DEFAULT_HYPERPARAMS, load_hyperparams
from test_resume import checkpoint_at_least, episode_rows, resume, start_training, uninterrupted, wait_for

BASELINES = ("framestack-ppo", "recurrent-ppo")
OBS_DIM = {"framestack-ppo": 60, "recurrent-ppo": 15}
STOMACH = "JEDP/Stomach-v0"
STEPS = 1024
N_STEPS = 256
"""Rollout length per env in these tests (ppo.yml's 512 x 2 envs would leave one update in STEPS)."""


def _short_hyperparams(folder: Path, **overrides) -> Path:
    """ppo.yml with rollouts of ``N_STEPS`` per env and ``overrides``; every other value is the paper's."""
    table = yaml.safe_load(DEFAULT_HYPERPARAMS.read_text())
    table[STOMACH].update(n_steps=N_STEPS, **overrides)
    path = folder / "ppo_short.yml"
    path.write_text(yaml.safe_dump(table))
    return path


@pytest.fixture(scope="module")
def hyperparams(tmp_path_factory) -> Path:
    """ppo.yml with shorter rollouts; every other value is the paper's."""
    return _short_hyperparams(tmp_path_factory.mktemp("hp"))


@pytest.fixture(scope="module")
def resume_hyperparams(tmp_path_factory) -> Path:
    """As ``hyperparams``, with 2 epochs per update: the resume tests check the mechanism, not learning, and
    Recurrent-PPO's 10 epochs of back-propagation through time are most of their cost."""
    return _short_hyperparams(tmp_path_factory.mktemp("hp"), n_epochs=2)


@pytest.fixture(scope="module")
def runs(tmp_path_factory, hyperparams) -> dict[str, Path]:
    out = tmp_path_factory.mktemp("runs")
    return {
        m: train(
            TrainConfig(
                method=m,
                steps=STEPS,
                n_envs=2,
                out=str(out),
                checkpoint_every=512,
                seed=1,
                hyperparams=str(hyperparams),
            ),
            progress_bar=False,
            argv=["jedp", "train", "--method", m],
        )
        for m in BASELINES
    }


def params(run: Path, method: str) -> np.ndarray:
    model = get_method(method).load(run / "model.zip")
    return np.concatenate([p.detach().numpy().ravel() for p in model.policy.parameters()])


# ---------------------------------------------------------------- registry
def test_baselines_are_registered_but_not_in_the_default_study():
    from jedp.study.config import StudyConfig, registered_methods

    assert registered_methods() == ("ppo", "jedp")
    assert StudyConfig().methods == ("ppo", "jedp")
    assert set(BASELINES) <= set(METHODS)
    assert (get_method("framestack-ppo").label, get_method("recurrent-ppo").label) == (
        "FrameStack-PPO",
        "Recurrent-PPO",
    )
    colors = [m.color for m in METHODS.values()]
    assert len(set(colors)) == len(colors), "every method needs its own colour"
    for name in BASELINES:
        assert not get_method(name).in_default_study
        assert get_method(name).observation_dim({}) == OBS_DIM[name]
    assert get_method("recurrent-ppo").algorithm_class().__name__ == "RecurrentPPO"
    assert get_method("recurrent-ppo").recurrent and not get_method("framestack-ppo").recurrent


def test_recurrent_hyperparams_are_ppos_with_an_lstm_policy():
    shared = load_hyperparams(STOMACH)
    hp = get_method("recurrent-ppo").resolve_hyperparams(shared)
    assert hp["policy"] == "MlpLstmPolicy" and shared["policy"] == "MlpPolicy"
    assert {k: v for k, v in hp["ppo"].items() if k != "policy_kwargs"} == {
        k: v for k, v in shared["ppo"].items() if k != "policy_kwargs"
    }
    pk = hp["ppo"]["policy_kwargs"]
    assert {k: pk[k] for k in shared["ppo"]["policy_kwargs"]} == shared["ppo"]["policy_kwargs"]
    assert pk["lstm_hidden_size"] == 256
    assert get_method("framestack-ppo").resolve_hyperparams(shared) == shared


# ---------------------------------------------------------------- the frame stack
def test_stacked_observations_start_filled_with_the_first_and_shift():
    env = StackedObservations(gym.make(STOMACH), 4)
    assert env.observation_space.shape == (60,)
    obs, _ = env.reset(seed=3)
    frames = obs.reshape(4, 15)
    assert (frames == frames[0]).all()
    history = [frames[0]]
    rng = np.random.default_rng(0)
    for _ in range(6):
        obs, *_ = env.step(rng.uniform(-0.4, 0.4, 5).astype(np.float32))
        history.append(obs.reshape(4, 15)[-1].copy())
        padded = [history[0]] * max(0, 4 - len(history)) + history[-4:]
        np.testing.assert_array_equal(obs.reshape(4, 15), np.stack(padded))
        assert env.observation_space.contains(obs)
    assert not np.array_equal(history[-1], history[-2])
    env.close()


def test_the_stacked_training_env_snapshots_for_exact_resume():
    """The whole env stack, frame buffer included, goes into a checkpoint and comes back (SnapshotEnv)."""
    env = make_env(STOMACH, "framestack-ppo", {}, {})
    env.reset(seed=0)
    act = np.full(5, 0.2, np.float32)
    for _ in range(5):
        env.step(act)
    blob = env.get_resume_blob()
    ahead = [env.step(act)[0] for _ in range(3)]
    env.set_resume_blob(blob)
    again = [env.step(act)[0] for _ in range(3)]
    np.testing.assert_array_equal(np.stack(ahead), np.stack(again))
    env.close()


# ---------------------------------------------------------------- training
@pytest.mark.parametrize("method", BASELINES)
def test_a_tiny_training_finishes_with_the_right_observation(runs, method):
    run = runs[method]
    assert run.name.startswith(f"JEDP-Stomach-v0__{method}__1__")
    for name in ("model.zip", "vecnormalize.pkl", "episodes.csv", "summary.json", "convergence.json"):
        assert (run / name).exists(), name
    assert json.loads((run / "summary.json").read_text())["num_timesteps"] >= STEPS
    assert read_episodes(run / "episodes.csv")
    model = load_model(run)
    assert model.observation_space.shape == (OBS_DIM[method],)
    assert model.policy.observation_space.shape == (OBS_DIM[method],)
    cfg = yaml.safe_load((run / "config.yaml").read_text())
    assert cfg["train"]["method"] == method
    assert cfg["hyperparams"]["policy"] == ("MlpLstmPolicy" if method == "recurrent-ppo" else "MlpPolicy")
    assert cfg["versions"]["sb3_contrib"] == "2.9.0"
    # The shared PPO hyperparameters reached the algorithm.
    assert (model.n_steps, model.batch_size, model.n_epochs, model.gamma) == (N_STEPS, 256, 10, 0.99)
    pi = [layer.out_features for layer in model.policy.mlp_extractor.policy_net if hasattr(layer, "out_features")]
    assert pi == [256, 128, 64, 32]
    if method == "recurrent-ppo":
        assert type(model).__name__ == "RecurrentPPO"
        assert model.policy.lstm_actor.input_size == 15 and model.policy.lstm_actor.hidden_size == 256
        assert model.policy.lstm_critic is not None
    else:
        assert type(model).__name__ == "PPO"


@pytest.mark.parametrize("method", BASELINES)
def test_adaptive_kl_runs_for_the_baselines(runs, method):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(next((runs[method] / "tb").iterdir())))
    acc.Reload()
    values = [e.value for e in acc.Scalars("train/kl_target")]
    assert len(values) == STEPS // (2 * N_STEPS)
    assert all(0 < v <= 0.03 + 1e-9 for v in values)


@pytest.mark.parametrize("method", BASELINES)
def test_a_finished_run_evaluates(runs, method, tmp_path):
    result = evaluate_run(runs[method], total_steps=300, progress=False, out=tmp_path / "eval.json")
    assert result["method"] == method and result["steps_run"] == 300
    assert result["episodes"], "300 steps hold at least one 100-step episode"
    overall = result["overall"]
    assert 0.0 <= overall["SR"] <= 100.0 and overall["AE"] > 0 and overall["episodes"] == len(result["episodes"])
    assert (tmp_path / "eval.json").is_file()


class _Recorder:
    """A policy wrapper that records every action; ``reset`` is forwarded unless ``forward_reset`` is off."""

    def __init__(self, policy, forward_reset: bool = True) -> None:
        self.policy, self.forward_reset, self.actions, self.obs = policy, forward_reset, [], []

    def reset(self) -> None:
        if self.forward_reset:
            self.policy.reset()

    def __call__(self, obs):
        self.obs.append(obs.copy())
        action = self.policy(obs)
        self.actions.append(np.array(action, copy=True))
        return action


def test_the_recurrent_policy_carries_its_state_and_resets_it_each_episode(runs):
    run = runs["recurrent-ppo"]
    policy = TrainedPolicy(run)
    assert policy.recurrent
    env, _ = make_eval_env(run, target_list="B")

    def episode(recorder):
        run_episode(env, recorder, target_index=1, seed=7, max_steps=40)
        return np.stack(recorder.actions)

    first = _Recorder(policy)
    a = episode(first)
    assert policy._state is not None
    b = episode(_Recorder(policy))
    np.testing.assert_array_equal(a, b)  # the second episode starts from a fresh LSTM state
    # Without the reset, the second episode would start from the first one's last state and act otherwise:
    # the check above can fail.
    stale = episode(_Recorder(policy, forward_reset=False))
    assert not np.array_equal(a, stale)
    # Within an episode the state is carried: a policy that forgets it every step acts otherwise.
    forgetful = []
    for obs in first.obs:
        action, _ = policy.model.predict(policy.normalize(obs), episode_start=np.ones(1, bool), deterministic=True)
        forgetful.append(action)
    np.testing.assert_array_equal(forgetful[0], a[0])
    assert not np.array_equal(np.stack(forgetful), a)
    env.close()


# ---------------------------------------------------------------- fine-tuning compatibility
def test_finetune_checks_name_the_method():
    def check(src: str, dst: str) -> None:
        check_finetune_compatible(Path("src_run"), TrainConfig(method=src), TrainConfig(method=dst))

    with pytest.raises(ValueError, match=r"--method recurrent-ppo \(Recurrent-PPO: RecurrentPPO MlpLstmPolicy\)"):
        check("recurrent-ppo", "ppo")
    with pytest.raises(ValueError, match=r"--method ppo .* this run uses --method recurrent-ppo"):
        check("ppo", "recurrent-ppo")
    with pytest.raises(ValueError, match=r"--method framestack-ppo \(60-D observations\) .* --method ppo \(15-D\)"):
        check("framestack-ppo", "ppo")
    for m in BASELINES:
        check(m, m)


# ---------------------------------------------------------------- exact resume
@pytest.mark.parametrize("method", BASELINES)
def test_sigkilled_baseline_training_resumes_bit_for_bit(tmp_path, resume_hyperparams, method):
    """As tests/test_resume.py for ppo/jedp, with 2 envs: killed after a checkpoint, resumed, equal to a run
    that was never interrupted (for Recurrent-PPO this needs the LSTM states in the checkpoint)."""
    total = 2048
    hp = str(resume_hyperparams)
    common = ("--method", method, "--checkpoint-every", "512", "--n-envs", "2", "--hyperparams", hp)
    proc = start_training(tmp_path / "killed", "--steps", str(total), *common)
    try:
        run = wait_for(checkpoint_at_least(tmp_path / "killed", 1024))
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
    step = json.loads((run / "checkpoints" / "latest.json").read_text())["num_timesteps"]
    assert step < total and not (run / "model.zip").exists()

    out = resume(run, total).stdout
    assert f"from step {step} (exact" in out
    if method == "recurrent-ppo":
        assert "LSTM states restored" in out

    reference = uninterrupted(tmp_path, total, *common)
    np.testing.assert_array_equal(params(run, method), params(reference, method))
    assert episode_rows(run) == episode_rows(reference)
