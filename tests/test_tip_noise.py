"""The tip sensor's noise (``tip_noise_mm``): on every observed tip position, never on the physics, seeded."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import jedp  # noqa: F401  (registers the env ids)
from jedp.jacobian import JacobianExploration

STOMACH = "JEDP/Stomach-v0"
ACTIONS = [np.array([0.2, -0.1, 0.0, 0.1, 0.3], np.float32)] * 12


def _run(env: gym.Env, seed: int = 3):
    obs, _ = env.reset(seed=seed)
    observed, true = [obs[:3].copy()], [env.unwrapped.physics.tip_pos_mm.copy()]
    for a in ACTIONS:
        obs, *_ = env.step(a)
        observed.append(obs[:3].copy())
        true.append(env.unwrapped.physics.tip_pos_mm.copy())
    return np.array(observed), np.array(true)


def test_noise_never_moves_the_physics_and_the_probes_see_it():
    """With the paper's physical probes in the loop: the same actions give the same robot, bit for bit, at any
    noise level; the observations and the probed J differ."""
    quiet = JacobianExploration(gym.make(STOMACH))
    noisy = JacobianExploration(gym.make(STOMACH, tip_noise_mm=0.5))
    obs_q, tip_q = _run(quiet)
    obs_n, tip_n = _run(noisy)
    np.testing.assert_array_equal(tip_q, tip_n)
    assert np.abs(obs_n - obs_q).max() > 0.1
    assert not np.allclose(quiet.last_jacobian, noisy.last_jacobian, atol=1e-2)


def test_observed_tip_errs_by_the_given_sd_around_the_truth():
    env = gym.make(STOMACH, tip_noise_mm=0.3)
    env.reset(seed=0)
    base = env.unwrapped
    errors = []
    for _ in range(400):
        obs, *_ = env.step(np.zeros(5, np.float32))
        errors.append(obs[:3] - (base.physics.tip_pos_mm - base.target_mm))
    errors = np.array(errors)
    assert np.all(np.abs(errors.std(axis=0) - 0.3) < 0.05)
    assert np.all(np.abs(errors.mean(axis=0)) < 0.05)


def test_noise_is_seeded_and_leaves_the_env_draws_alone():
    a1, _ = _run(gym.make(STOMACH, tip_noise_mm=0.2), seed=7)
    a2, _ = _run(gym.make(STOMACH, tip_noise_mm=0.2), seed=7)
    b, _ = _run(gym.make(STOMACH, tip_noise_mm=0.2), seed=8)
    np.testing.assert_array_equal(a1, a2)
    assert not np.array_equal(a1, b)
    # The targets and motion phases an unseeded reset draws are the noise-free env's.
    quiet, noisy = gym.make(STOMACH), gym.make(STOMACH, tip_noise_mm=0.2)
    quiet.reset(seed=11)
    noisy.reset(seed=11)
    for _ in range(5):
        quiet.reset()
        noisy.reset()
        assert quiet.unwrapped.target_index == noisy.unwrapped.target_index
        np.testing.assert_array_equal(quiet.unwrapped.physics.tip_pos_mm, noisy.unwrapped.physics.tip_pos_mm)


@pytest.mark.parametrize("bad", [-0.1, float("nan"), float("inf"), "0.2"])
def test_bad_noise_is_refused(bad):
    with pytest.raises(ValueError, match="tip_noise_mm"):
        gym.make(STOMACH, tip_noise_mm=bad)


def test_evaluation_passes_the_noise_to_the_env_and_records_it(tmp_path):
    from jedp.evaluate.evaluate import evaluate_controller

    out = tmp_path / "eval.json"
    res = evaluate_controller("random", env_id=STOMACH, total_steps=40, tip_noise_mm=0.25, out=out, progress=False)
    assert res["env_kwargs"]["tip_noise_mm"] == 0.25
    quiet = evaluate_controller("random", env_id=STOMACH, total_steps=40, out=tmp_path / "q.json", progress=False)
    assert "tip_noise_mm" not in quiet["env_kwargs"]  # noise-free records read as before


@pytest.mark.parametrize("name", ["jacobian", "jacobian-physical", "model-less"])
def test_controllers_steer_by_the_sensor_reading(name):
    """A controller knows the tip only through the sensor: at noise 0 its reading is the true tip (so the
    committed controller results stand, bit for bit); with noise its actions change, reproducibly per seed."""
    from jedp.controllers import make_controller

    def actions(noise: float) -> np.ndarray:
        env = gym.make(STOMACH, tip_noise_mm=noise)
        obs, _ = env.reset(seed=5, options={"target_index": 2})
        controller = make_controller(name, env)
        controller.reset()
        out = []
        for _ in range(6):
            a = controller(obs)
            out.append(a)
            obs, *_ = env.step(a)
        env.close()
        return np.array(out)

    quiet, noisy = actions(0.0), actions(0.3)
    assert not np.array_equal(quiet, noisy)
    np.testing.assert_array_equal(noisy, actions(0.3))
    env = gym.make(STOMACH)
    env.reset(seed=0)
    np.testing.assert_array_equal(env.unwrapped.read_tip_mm(), env.unwrapped.physics.tip_pos_mm)
