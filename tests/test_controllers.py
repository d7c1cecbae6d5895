"""The non-learning controllers: the Broyden update, and each controller reaching the Stomach-v0 targets."""

from __future__ import annotations

import itertools

import gymnasium as gym
import numpy as np
import pytest

from jedp.controllers import CONTROLLERS, make_controller
from jedp.controllers.model_less import ModelLessController, broyden_update
from jedp.evaluate.rollout import run_episode

V0 = "JEDP/Stomach-v0"


@pytest.fixture(scope="module")
def env():
    e = gym.make(V0, target_list="B")
    yield e
    e.close()


def test_broyden_update_converges_to_a_linear_map():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(3, 5))
    jac = np.zeros((3, 5))
    errors = [np.linalg.norm(jac - a) / np.linalg.norm(a)]
    for _ in range(200):
        dq = rng.normal(scale=0.1, size=5)
        jac = broyden_update(jac, dq, a @ dq, alpha=1.0)
        errors.append(np.linalg.norm(jac - a) / np.linalg.norm(a))
    assert errors[-1] < 1e-3
    assert errors[10] < 0.5 * errors[0] and errors[100] < errors[10]
    # With alpha = 1 each update removes J's error along dq, and nothing else: the error never grows.
    assert all(later <= earlier + 1e-12 for earlier, later in itertools.pairwise(errors))


def test_broyden_update_fits_the_latest_move_and_skips_a_null_one():
    rng = np.random.default_rng(1)
    jac, dq, dx = rng.normal(size=(3, 5)), rng.normal(size=5), rng.normal(size=3)
    np.testing.assert_allclose(broyden_update(jac, dq, dx, alpha=1.0) @ dq, dx)
    half = broyden_update(jac, dq, dx, alpha=0.5) @ dq
    np.testing.assert_allclose(half, 0.5 * (jac @ dq + dx))
    assert broyden_update(jac, np.zeros(5), dx, alpha=1.0) is jac


def test_model_less_is_registered_and_checks_its_settings(env):
    assert CONTROLLERS["model-less"] is ModelLessController
    with pytest.raises(ValueError, match="alpha"):
        make_controller("model-less", env, alpha=0.0)


@pytest.mark.parametrize(
    "name", ["fixed-jacobian", "model-less", "jacobian", "jacobian-physical", "jacobian-multiplexed", "jacobian-loop"]
)
def test_each_controller_reaches_the_stomach_v0_targets(env, name):
    policy = make_controller(name, env)
    successes = sum(run_episode(env, policy, target_index=i, seed=1000)[0].success for i in range(10))
    assert successes >= 8, f"{name} reached {successes} of 10 targets"


def test_model_less_probes_physically_at_reset_and_rarely_after(env):
    policy = make_controller("model-less", env)
    probings, steps = 0, 0
    for i in range(10):
        episode, n, _ = run_episode(env, policy, target_index=i, seed=1000)
        assert policy.probings >= 1  # the probing at reset
        assert episode.probe_path_mm > 0  # physical probes: the tip moved
        probings += policy.probings
        steps += n
    assert probings <= 10 + steps / 10, f"{probings} probings in {steps} steps"


def test_model_less_reprobes_when_its_jacobian_keeps_missing(env):
    """Counter check: with a zero threshold every step misses, so it re-probes after every step."""
    policy = make_controller("model-less", env, reprobe_threshold=0.0, reprobe_steps=1)
    _, steps, _ = run_episode(env, policy, target_index=0, seed=1000)
    assert steps > 5
    assert policy.probings == steps  # once at reset, then before every decision after the first
