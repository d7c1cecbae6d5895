"""The realizable probings of the probing issue: ``probing="loop"`` and ``"multiplexed"`` (physical, no rewind)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import jedp  # noqa: F401  (registers the env ids)
from jedp.envs import AnatomyEnv
from jedp.jacobian import JacobianExploration
from jedp.jacobian.wrapper import MULTIPLEX_DESIGN, PROBINGS
from test_ablations import _GlidingTargetEnv, _jacobian_here  # the controlled-drift scene

STOMACH_V1 = "JEDP/Stomach-v1"


@pytest.mark.parametrize("probing", ["loop", "multiplexed"])
def test_a_fitted_probing_removes_a_steady_drift(probing):
    """The robot at rest in Stomach-v0, the target gliding at constant speed: the drift term absorbs the target's
    motion, so the J equals the one probed with the target at rest (where the paper's probing carries it)."""
    gliding, still = _GlidingTargetEnv(), AnatomyEnv("stomach")
    obs_g, _ = gliding.reset(seed=0)
    obs_s, _ = still.reset(seed=0)
    j_fit = _jacobian_here(JacobianExploration(gliding, features="tip", probing=probing), obs_g)
    j_still = _jacobian_here(JacobianExploration(still, features="tip", probing=probing), obs_s)
    j_paper = _jacobian_here(JacobianExploration(gliding, features="tip"), obs_g)
    np.testing.assert_allclose(j_fit, j_still, atol=1e-3)
    assert np.linalg.norm(j_paper - j_still) > 100 * np.linalg.norm(j_fit - j_still)


def test_fitted_probings_agree_with_the_paper_where_the_robot_responds_at_once():
    """Stomach-v0 at rest: no drift and a near-quasi-static robot, so every probing measures about the same J."""
    env = AnatomyEnv("stomach")
    obs, _ = env.reset(seed=0)
    jacs = {p: _jacobian_here(JacobianExploration(env, features="tip", probing=p), obs) for p in PROBINGS}
    for p in ("loop", "multiplexed"):
        cos = (jacs[p].ravel() @ jacs["sequential"].ravel()) / (
            np.linalg.norm(jacs[p]) * np.linalg.norm(jacs["sequential"])
        )
        assert cos > 0.95, (p, cos)


@pytest.mark.parametrize("probing", ["loop", "multiplexed"])
def test_a_fitted_probing_costs_the_papers_periods_and_returns_the_command(probing):
    t = {}
    for p in ("sequential", probing):
        env = JacobianExploration(gym.make(STOMACH_V1), probing=p)
        env.reset(seed=0)
        base = env.unwrapped
        cmd = base.physics.actuation_mm.copy()
        t0 = base.physics.data.time
        env.step(np.array([0.1, 0.0, 0.0, 0.0, 0.2], np.float32))
        t[p] = base.physics.data.time - t0
        step = np.clip(cmd + np.array([0.1, 0, 0, 0, 0.2]) * base.action_gains_mm, *base.actuation_limits_mm)
        np.testing.assert_allclose(base.physics.actuation_mm, step, atol=1e-9)
        env.close()
    assert t[probing] == pytest.approx(t["sequential"])


def test_multiplexed_moves_several_dofs_per_period():
    assert (MULTIPLEX_DESIGN.sum(axis=1) >= 2).all()
    moves = np.diff(np.vstack([np.zeros(5), MULTIPLEX_DESIGN, np.zeros(5)]), axis=0)
    assert abs(np.linalg.det(np.hstack([moves, np.ones((6, 1))]))) > 0.5  # J and drift identifiable


def test_fitted_probings_refuse_rewinding_and_a_second_drift_correction():
    env = gym.make(STOMACH_V1)
    with pytest.raises(ValueError, match="physical"):
        JacobianExploration(env, mode="snapshot", probing="loop")
    with pytest.raises(ValueError, match="drift_correction"):
        JacobianExploration(env, probing="multiplexed", drift_correction=True)
    with pytest.raises(ValueError, match="probing must be one of"):
        JacobianExploration(env, probing="hadamard")
