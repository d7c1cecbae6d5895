"""Asynchronous rollouts (``--rollout async``): deterministic, exactly resumable, and PPO's bookkeeping intact."""

from __future__ import annotations

import json
import pickle

import numpy as np
import pytest
import yaml

from jedp.runs import read_episodes
from jedp.train import TrainConfig, train
from test_resume import episode_rows, params


def _train(tmp_path, seed: int, steps: int = 1024, n_envs: int = 2):
    cfg = TrainConfig(method="ppo", steps=steps, n_envs=n_envs, out=str(tmp_path), seed=seed, rollout="async")
    return train(cfg, progress_bar=False)


@pytest.fixture(scope="module")
def async_run(tmp_path_factory):
    """A 2-env async training of 2048 steps (two rollouts, two updates), seed 3."""
    return _train(tmp_path_factory.mktemp("async_a"), 3, steps=2048)


def test_same_seed_same_async_training(async_run, tmp_path):
    """Which thread finishes first never matters: two runs of one seed are identical, another seed is not."""
    again = _train(tmp_path / "b", 3, steps=2048)
    np.testing.assert_array_equal(params(async_run), params(again))
    assert episode_rows(async_run) == episode_rows(again) and len(episode_rows(again)) > 0
    other = _train(tmp_path / "c", 4)  # one rollout: its episodes differ from seed 3's first ones
    assert episode_rows(other) != [r for r in episode_rows(async_run) if r["step"] <= 1024]
    summary = json.loads((async_run / "summary.json").read_text())
    assert summary["rollout"] == "async" and summary["num_timesteps"] == 2048


def test_async_rollouts_keep_ppo_bookkeeping(async_run):
    """Episodes are logged in step order, each once; the observation statistics count every step's observation."""
    rows = read_episodes(async_run / "episodes.csv")
    assert [r["episode"] for r in rows] == list(range(1, len(rows) + 1))
    assert [r["step"] for r in rows] == sorted(r["step"] for r in rows)
    # 100-step episodes (the time limit) or shorter, in 2 envs: at least 2048 / 100 episode ends.
    assert len(rows) >= 20
    with (async_run / "vecnormalize.pkl").open("rb") as fh:
        norm = pickle.load(fh)
    # The reset observations plus one per env step (VecNormalize's count starts at 1e-4).
    assert round(norm.obs_rms.count) == 2 + 2048


@pytest.mark.parametrize("vec_env", ["auto", "subproc"])
def test_async_training_resumes_bit_for_bit(tmp_path, vec_env):
    """A run continued from a checkpoint equals an uninterrupted one: the envs, PPO's last observation and each
    env's action generator come back (``resume.pkl``), in threads and in actor processes. The SIGKILL path
    itself is the lockstep tests' (same code)."""
    common = {"method": "ppo", "n_envs": 1, "seed": 4, "rollout": "async", "checkpoint_every": 512, "vec_env": vec_env}
    reference = train(TrainConfig(steps=2048, out=str(tmp_path / "reference"), **common), progress_bar=False)
    first = train(TrainConfig(steps=1024, out=str(tmp_path / "resumed"), **common), progress_bar=False)
    resumed = train(TrainConfig(**common), resume=first, total_steps=2048, progress_bar=False)
    assert resumed == first
    np.testing.assert_array_equal(params(resumed), params(reference))
    assert episode_rows(resumed) == episode_rows(reference)


def test_async_rollouts_are_refused_where_they_do_not_apply():
    with pytest.raises(ValueError, match="rollout must be one of"):
        TrainConfig(rollout="eager")
    from sb3_contrib import RecurrentPPO

    from jedp.train.async_rollouts import use_async_rollouts

    with pytest.raises(ValueError, match="built for PPO, not RecurrentPPO"):
        use_async_rollouts(RecurrentPPO.__new__(RecurrentPPO))


def test_actor_processes_train_exactly_like_threads(async_run, tmp_path):
    """``--vec-env subproc``: each env's loop runs in its worker process on a copy of the policy, with the same
    frozen statistics and generator, so the run is the threaded one bit for bit (two rollouts: the generators and
    statistics carry over)."""
    cfg = TrainConfig(method="ppo", steps=2048, n_envs=2, out=str(tmp_path), seed=3, rollout="async", vec_env="subproc")
    run = train(cfg, progress_bar=False)
    np.testing.assert_array_equal(params(run), params(async_run))
    assert episode_rows(run) == episode_rows(async_run)


def test_an_actor_process_sends_its_exception_back():
    """A failing loop in a worker comes back as a value (re-raised by ``collect_rollouts``), so the worker lives on."""
    import gymnasium as gym
    import torch as th
    from stable_baselines3 import PPO

    from jedp.train.async_rollouts import FrozenObsNormalizer, _EnvLoop, _run_in_worker

    class Failing(gym.Wrapper):
        def step(self, action):
            raise ValueError("env failed")

    env = gym.make("JEDP/Stomach-v0")
    policy = PPO("MlpPolicy", env, device="cpu", seed=0).policy
    loop = _EnvLoop(policy, env.observation_space, env.action_space)
    obs, _ = env.reset(seed=0)
    loop_blob = pickle.dumps(loop)
    payload = pickle.dumps((obs, th.Generator().get_state(), FrozenObsNormalizer(), 4))
    answer = _run_in_worker(Failing(env), loop_blob, payload)
    assert isinstance(answer, ValueError) and "env failed" in str(answer)
    trace, state = _run_in_worker(env, loop_blob, payload)
    assert len(trace.infos) == 4 and state.dtype == np.uint8


def test_the_functional_policy_step_equals_the_modules_bit_for_bit():
    """The loop's batch-1 policy step on the layers' tensors gives the module path's action, value and log-prob
    exactly, and a policy that is not a plain MLP takes the module path."""
    import gymnasium as gym
    import torch as th
    from stable_baselines3 import PPO

    from jedp.train.async_rollouts import _EnvLoop, _mlp_layers
    from jedp.train.hyperparams import load_hyperparams

    env = gym.make("JEDP/Stomach-v0")
    kwargs = load_hyperparams("JEDP/Stomach-v0")["ppo"]["policy_kwargs"]
    policy = PPO("MlpPolicy", env, policy_kwargs=kwargs, device="cpu", seed=0).policy
    fast, slow = (_EnvLoop(policy, env.observation_space, env.action_space) for _ in range(2))
    fast._numpy = slow._numpy = None  # the exact (torch) step
    slow._layers = None
    rng = np.random.default_rng(0)
    with th.no_grad():
        for seed in range(20):
            obs = rng.normal(0.0, 3.0, 15).astype(np.float32)
            a = fast._act(obs, th.Generator().manual_seed(seed))
            b = slow._act(obs, th.Generator().manual_seed(seed))
            np.testing.assert_array_equal(a[0], b[0])
            assert a[1:] == b[1:]
    assert fast._layers and _mlp_layers(policy) is not None
    policy.mlp_extractor.policy_net.append(th.nn.Identity())  # not Linear / activation pairs
    assert _mlp_layers(policy) is None


def test_the_numpy_policy_step_equals_torchs_up_to_float32_rounding(monkeypatch):
    """The default batch-1 step (numpy float32) draws the same noise from the env's generator and gives torch's
    action, value and log-prob to float32 rounding, for tanh and ReLU MLPs; ``exact`` selects torch's kernels."""
    import gymnasium as gym
    import torch as th
    from stable_baselines3 import PPO

    from jedp.train.async_rollouts import _EnvLoop

    env = gym.make("JEDP/Stomach-v0")
    for activation in (th.nn.Tanh, th.nn.ReLU):
        kwargs = {"net_arch": {"pi": [64, 32], "vf": [64, 32]}, "activation_fn": activation, "log_std_init": -0.5}
        policy = PPO("MlpPolicy", env, policy_kwargs=kwargs, device="cpu", seed=0).policy
        fast, exact = (_EnvLoop(policy, env.observation_space, env.action_space) for _ in range(2))
        exact._numpy = None
        assert fast._numpy is not None
        rng = np.random.default_rng(1)
        with th.no_grad():
            for seed in range(20):
                obs = rng.normal(0.0, 3.0, 15).astype(np.float32)
                gens = [th.Generator().manual_seed(seed) for _ in range(2)]
                a, b = fast._act(obs, gens[0]), exact._act(obs, gens[1])
                assert a[0].dtype == np.float32
                np.testing.assert_allclose(a[0], b[0], rtol=1e-5, atol=1e-6)
                np.testing.assert_allclose(a[1:], b[1:], rtol=1e-5, atol=1e-5)
                assert th.equal(gens[0].get_state(), gens[1].get_state())  # the same draws
    monkeypatch.setattr(_EnvLoop, "exact", True)
    assert _EnvLoop(policy, env.observation_space, env.action_space)._numpy is None


def test_a_study_pins_its_rollout_and_older_folders_still_resume(tmp_path):
    """``--rollout async`` reaches every training stage; ``auto`` is async for the PPO methods and lockstep for the
    LSTM one; a folder from before ``auto`` (no rollout in its settings) resumes as the lockstep study it is, a
    folder keeps the rollout it was made with, and another explicit rollout for it is refused."""
    from jedp.runs.config import DEFAULT_ROLLOUT
    from jedp.study.config import StudyConfig
    from jedp.study.grid import build_grid
    from jedp.study.run import for_folder, study_rollout
    from jedp.study.stages import EVALUATE

    fast = StudyConfig(budget="smoke", rollout="async")
    assert fast.settings()["rollout"] == "async"
    trainings = [s for s in build_grid(fast) if s.kind != EVALUATE]
    assert all(s.params["rollout"] == "async" and s.params["vec_env"] == "subproc" for s in trainings)
    with pytest.raises(ValueError, match="built for PPO"):
        StudyConfig(methods=("ppo", "recurrent-ppo"), rollout="async")

    auto = StudyConfig(budget="smoke", methods=("ppo", "recurrent-ppo"), rollout="auto")
    assert auto.settings()["rollout"] == "auto"
    by_method = {s.method: s.params["rollout"] for s in build_grid(auto) if s.kind != EVALUATE}
    assert by_method == {"ppo": "async", "recurrent-ppo": "lockstep"}

    old = tmp_path / "old"  # a folder written before the option: its settings name no rollout
    old.mkdir()
    legacy = StudyConfig(budget="smoke", rollout="lockstep").settings()
    assert "rollout" not in legacy
    (old / "state.json").write_text(json.dumps({"settings": legacy}))
    assert study_rollout(None, old) == "lockstep"
    resumed = StudyConfig(budget="smoke", rollout=study_rollout(None, old))
    assert all(
        s.params["rollout"] == "lockstep" and "vec_env" not in s.params
        for s in build_grid(resumed)
        if s.kind != EVALUATE
    )
    assert StudyConfig.from_settings(legacy).rollout == "lockstep"
    with pytest.raises(ValueError, match="made with --rollout lockstep"):
        study_rollout("async", old)
    made_auto = tmp_path / "auto"
    made_auto.mkdir()
    (made_auto / "state.json").write_text(json.dumps({"settings": auto.settings()}))
    assert study_rollout(None, made_auto) == "auto"  # a folder keeps its own
    assert for_folder(StudyConfig(budget="smoke"), made_auto).rollout == "auto"
    assert study_rollout(None, tmp_path / "new") == DEFAULT_ROLLOUT == StudyConfig().rollout


def test_a_new_run_records_the_rollout_auto_chose(tmp_path):
    from jedp.cli.main import build_parser
    from jedp.runs.config import DEFAULT_ROLLOUT, resolve_rollout

    assert build_parser().parse_args(["train"]).rollout == DEFAULT_ROLLOUT  # jedp train's default
    assert TrainConfig().rollout == "lockstep"  # code and configs from before auto train as they did
    fast = resolve_rollout(TrainConfig(method="ppo", n_envs=2, rollout="auto"))
    assert (fast.rollout, fast.vec_env) == ("async", "subproc")
    assert resolve_rollout(TrainConfig(method="recurrent-ppo", n_envs=2, rollout="auto")).rollout == "lockstep"
    assert resolve_rollout(TrainConfig(method="ppo", n_envs=1, rollout="auto")).vec_env == "dummy"
    kept = resolve_rollout(TrainConfig(method="ppo", n_envs=2, rollout="lockstep"))
    assert (kept.rollout, kept.vec_env) == ("lockstep", "thread")
    with pytest.raises(ValueError, match="built for PPO"):
        TrainConfig(method="recurrent-ppo", rollout="async")
    run = train(
        TrainConfig(method="ppo", steps=1024, n_envs=2, out=str(tmp_path), seed=0, rollout="auto"), progress_bar=False
    )
    recorded = yaml.safe_load((run / "config.yaml").read_text())["train"]
    assert (recorded["rollout"], recorded["vec_env"]) == ("async", "subproc")
    assert json.loads((run / "summary.json").read_text())["rollout"] == "async"


def test_a_run_from_before_auto_resumes_lockstep(tmp_path):
    """A run folder whose config names no rollout (written before the option) trained lockstep: it loads so."""
    from jedp.runs.folder import load_run_config

    run = train(
        TrainConfig(method="ppo", steps=1024, n_envs=2, out=str(tmp_path), seed=0, rollout="lockstep"),
        progress_bar=False,
    )
    raw = yaml.safe_load((run / "config.yaml").read_text())
    del raw["train"]["rollout"]
    (run / "config.yaml").write_text(yaml.safe_dump(raw, sort_keys=False))
    assert load_run_config(run).rollout == "lockstep"


def test_jedp_rl_trains_with_async_rollouts(tmp_path):
    run = train(
        TrainConfig(method="jedp", steps=1024, n_envs=2, out=str(tmp_path), seed=0, rollout="async"),
        progress_bar=False,
    )
    assert json.loads((run / "summary.json").read_text())["num_timesteps"] == 1024  # one rollout of 512 x 2
    # 512 steps per env, episodes of at most 100 steps: at least 5 ends in each env.
    assert len(read_episodes(run / "episodes.csv")) >= 10


def test_a_failing_env_loop_stops_the_others_and_raises():
    """An exception in one env's loop reaches ``learn`` at once, and the other loops stop instead of finishing the
    rollout (the failing env is not the first one ``collect_rollouts`` waits for)."""
    import gymnasium as gym
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv

    from jedp.train.async_rollouts import use_async_rollouts

    venv = DummyVecEnv([lambda: gym.make("JEDP/Stomach-v0")] * 2)
    model = use_async_rollouts(PPO("MlpPolicy", venv, n_steps=400, batch_size=100, seed=0, device="cpu"))
    steps = [0, 0]

    def counting(i, step):
        def wrapped(action):
            steps[i] += 1
            if i == 1 and steps[1] == 3:
                raise ValueError("env 1 failed")
            return step(action)

        return wrapped

    for i, env in enumerate(venv.envs):
        env.step = counting(i, env.step)
    with pytest.raises(ValueError, match="env 1 failed"):
        model.learn(400)
    assert steps[1] == 3 and steps[0] < 400


def test_async_rollouts_equal_lockstep_ones_without_their_two_changes(tmp_path, monkeypatch):
    """With observation normalization off and the actions drawn from torch's global RNG (as lockstep PPO draws
    them), one env's asynchronous rollouts give exactly lockstep PPO's training: the reward normalization, the
    time-limit bootstrap, the buffer and the callbacks are SB3's, and only the two documented changes differ."""
    import torch as th
    import yaml

    from jedp.train.async_rollouts import AsyncRolloutPPO, _EnvLoop
    from jedp.train.hyperparams import DEFAULT_HYPERPARAMS

    table = yaml.safe_load(DEFAULT_HYPERPARAMS.read_text())
    for entry in table.values():
        entry["normalize"] = "{'norm_obs': False, 'norm_reward': True, 'clip_obs': 10.0}"
    hp = tmp_path / "ppo.yml"
    hp.write_text(yaml.safe_dump(table))
    monkeypatch.setattr(AsyncRolloutPPO, "_generators", lambda self: [th.default_generator])
    monkeypatch.setattr(_EnvLoop, "exact", True)  # torch's kernels: lockstep PPO's numbers bit for bit
    common = {"method": "ppo", "steps": 1024, "n_envs": 1, "seed": 1, "hyperparams": str(hp)}  # two updates
    runs = {
        r: train(TrainConfig(rollout=r, out=str(tmp_path / r), **common), progress_bar=False)
        for r in ("lockstep", "async")
    }
    np.testing.assert_array_equal(params(runs["lockstep"]), params(runs["async"]))
    assert episode_rows(runs["lockstep"]) == episode_rows(runs["async"])
