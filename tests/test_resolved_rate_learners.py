"""The learners that use J as the resolved-rate controllers do: jedp-rr (a feature) and jedp-residual."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import jedp  # noqa: F401  (registers the env ids)
from jedp.controllers import make_controller
from jedp.envs.layout import OBS_LAYOUT
from jedp.jacobian import JacobianExploration, augmented_dim, resolved_rate_action, shrinkage
from jedp.methods import get_method
from jedp.methods.resolved_rate import ResidualResolvedRate, ResolvedRateFeature
from jedp.runs.config import default_jacobian_settings

STOMACH = "JEDP/Stomach-v0"


def _make(name: str, env_id: str = STOMACH) -> gym.Env:
    return get_method(name).make_env(env_id, {}, default_jacobian_settings())


def test_feature_is_the_resolved_rate_action_on_the_observed_j_and_tip():
    env = _make("jedp-rr")
    d = OBS_LAYOUT.dim
    obs, _ = env.reset(seed=2)
    assert obs.shape == (d + 5,)  # [o, a_rr]: the registered learners do not feed vec(J)
    for a in [np.zeros(5), np.array([0.2, 0.0, -0.1, 0.0, 0.3])]:
        jac = env.env.last_jacobian.astype(np.float64) / shrinkage(0.05, 0.01)
        expected = resolved_rate_action(jac[:, :3], -obs[:3].astype(np.float64))
        np.testing.assert_allclose(obs[d:], expected, atol=1e-6)
        # It points the tip at the target: the move J predicts reduces the tip - target error.
        predicted = obs[:3] + expected @ jac[:, :3]
        assert np.linalg.norm(predicted) < np.linalg.norm(obs[:3])
        obs, *_ = env.step(a.astype(np.float32))


def test_residual_with_a_zero_policy_is_the_physical_resolved_rate_controller():
    """Same physical probes, same analytic action: a zero residual drives the robot as ``jacobian-physical`` does
    (up to the float32 observation the feature reads: within 10 micrometres over 20 steps of Stomach-v0). The
    wrapper probes after each step, the controller before its next one: the tips compare after the probes."""
    residual = _make("jedp-residual")
    residual.reset(seed=4, options={"target_index": 1})
    plain = gym.make(STOMACH)
    obs, _ = plain.reset(seed=4, options={"target_index": 1})
    controller = make_controller("jacobian-physical", plain)
    controller.reset()
    tips_r, tips_c = [], []
    for _ in range(20):
        tips_r.append(residual.unwrapped.physics.tip_pos_mm.copy())
        _, _, term_r, _, info = residual.step(np.zeros(5, np.float32))
        assert np.abs(info["resolved_rate_action"]).max() > 0
        action = controller(obs)  # probes first
        tips_c.append(plain.unwrapped.physics.tip_pos_mm.copy())
        obs, _, term_c, _, _ = plain.step(action)
        assert term_r == term_c
        if term_r:
            break
    np.testing.assert_allclose(tips_r, tips_c, atol=1e-2)
    assert np.linalg.norm(tips_c[-1] - tips_c[0]) > 5.0, "the controller must have moved the tip"


def test_residual_adds_the_policy_action_and_refuses_a_nan():
    env = _make("jedp-residual")
    env.reset(seed=0)
    added = env.env.last_resolved_rate.copy()
    cmd = env.unwrapped.physics.actuation_mm.copy()
    a = np.array([-0.1, 0.1, 0.0, 0.0, -0.2], np.float32)
    env.step(a)
    applied = np.clip(a + added, -0.4, 0.4)
    # The command moved by what the sum asked (within the actuation limits, which the env clips).
    low, high = env.unwrapped.actuation_limits_mm
    np.testing.assert_allclose(
        env.unwrapped.physics.actuation_mm, np.clip(cmd + applied * env.unwrapped.action_gains_mm, low, high)
    )
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([np.nan, 0, 0, 0, 0], np.float32))


def test_jacobian_inputs_keeps_vec_j_before_the_same_feature():
    """``jacobian_inputs=True`` is ``[o, vec(J), a_rr]``: the same a_rr as the registered ``[o, a_rr]``."""
    wide = ResolvedRateFeature(JacobianExploration(gym.make(STOMACH)))
    narrow = _make("jedp-rr")
    d = augmented_dim("all")
    obs_w, _ = wide.reset(seed=3)
    obs_n, _ = narrow.reset(seed=3)
    assert obs_w.shape == (d + 5,)
    np.testing.assert_array_equal(obs_w[: OBS_LAYOUT.dim], obs_n[: OBS_LAYOUT.dim])
    np.testing.assert_array_equal(obs_w[OBS_LAYOUT.dim : d], wide.env.last_jacobian.reshape(-1))
    np.testing.assert_array_equal(obs_w[d:], obs_n[OBS_LAYOUT.dim :])


def test_residual_starts_near_its_controller():
    hp = get_method("jedp-residual").resolve_hyperparams({"ppo": {"policy_kwargs": {"net_arch": [8]}}})
    assert hp["ppo"]["policy_kwargs"] == {"net_arch": [8], "log_std_init": -2.0}
    assert "log_std_init" not in get_method("jedp-rr").resolve_hyperparams({"ppo": {}})["ppo"].get("policy_kwargs", {})


def test_wrappers_refuse_the_wrong_inner_env():
    with pytest.raises(ValueError, match="JacobianExploration"):
        ResolvedRateFeature(gym.make(STOMACH))
    with pytest.raises(ValueError, match="ResolvedRateFeature"):
        ResidualResolvedRate(JacobianExploration(gym.make(STOMACH)))
    with pytest.raises(ValueError, match="gain"):
        ResolvedRateFeature(JacobianExploration(gym.make(STOMACH)), gain=float("nan"))
