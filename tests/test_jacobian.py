"""Phase 1: the ridge estimator and the exploration wrapper."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import jedp  # noqa: F401
from jedp.jacobian import JacobianExploration, augmented_dim, estimate_jacobian, shrinkage


def _linear_system(rng, d_a=5, d_o=15):
    return rng.normal(size=(d_a, d_o))


def test_recovers_linear_jacobian_up_to_ridge_shrinkage():
    rng = np.random.default_rng(0)
    j_true = _linear_system(rng)
    delta, lam = 0.05, 0.01
    da = delta * np.eye(5)
    o = rng.normal(size=15)
    # o' = o + a J_true for each exploratory action (row vector a = column of dA).
    do = np.stack([(o + da[:, i] @ j_true) - o for i in range(5)])
    j = estimate_jacobian(da, do, lam)
    np.testing.assert_allclose(j, shrinkage(delta, lam) * j_true, rtol=1e-10, atol=1e-12)
    assert shrinkage(delta, lam) == pytest.approx(delta**2 / (delta**2 + lam))
    np.testing.assert_allclose(estimate_jacobian(da, do, 0.0), j_true, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(estimate_jacobian(da, do, 1e-12), j_true, rtol=1e-6)


def test_general_exploration_matrix_least_squares():
    rng = np.random.default_rng(1)
    j_true = _linear_system(rng, 3, 4)
    da = rng.normal(size=(3, 8))  # more moves than DOFs, not orthogonal
    do = da.T @ j_true
    np.testing.assert_allclose(estimate_jacobian(da, do, 0.0), j_true, rtol=1e-9, atol=1e-10)


def test_batched_shapes_and_dtypes():
    rng = np.random.default_rng(2)
    j_true = rng.normal(size=(7, 5, 15))
    da = np.broadcast_to(0.05 * np.eye(5), (7, 5, 5))
    do = np.einsum("bij,bik->bjk", da, j_true)  # rows: da_i^T J
    j = estimate_jacobian(da, do)
    assert j.shape == (7, 5, 15)
    assert j.dtype == np.float64
    for b in range(7):
        np.testing.assert_allclose(j[b], estimate_jacobian(da[b], do[b]))
    j32 = estimate_jacobian(da.astype(np.float32), do.astype(np.float32))
    assert j32.dtype == np.float32


def test_estimator_rejects_bad_input():
    with pytest.raises(ValueError, match="exploratory moves"):
        estimate_jacobian(np.eye(5), np.zeros((4, 15)))
    with pytest.raises(ValueError, match="ridge"):
        estimate_jacobian(np.eye(5), np.zeros((5, 15)), ridge=-1.0)


@pytest.fixture(scope="module")
def stomach_factory():
    def make(**kw):
        return gym.make("JEDP/Stomach-v0", **kw)

    return make


def _drive_into_contact(env, max_steps: int = 80) -> np.ndarray:
    """Bend hard towards +z and insert until the robot touches the wall; return the last observation."""
    for _ in range(max_steps):
        obs, *_ = env.step(np.array([0, 0.4, 0, 0, 0.4], np.float32))
        if obs[14] > 0:
            return obs
    raise AssertionError("the robot never touched the wall")


def _record_collision_flags(base, monkeypatch) -> list[bool]:
    """Spy on physics.step: one entry per call, True when collision detection was off."""
    import mujoco

    seen: list[bool] = []
    original = base.physics.step

    def spy(n=None):
        seen.append(bool(base.model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT))
        return original(n)

    monkeypatch.setattr(base.physics, "step", spy)
    return seen


def test_wrapper_observation_shapes(stomach_factory):
    env = JacobianExploration(stomach_factory())
    obs, _ = env.reset(seed=0)
    assert obs.shape == (90,) == env.observation_space.shape
    assert augmented_dim("all") == 90
    tip = JacobianExploration(stomach_factory(), features="tip")
    obs, _ = tip.reset(seed=0)
    assert obs.shape == (30,) == tip.observation_space.shape
    obs, *_ = tip.step(np.zeros(5, np.float32))
    assert tip.observation_space.contains(obs)


def test_wrapper_passes_sb3_check(stomach_factory):
    sb3_check_env(JacobianExploration(stomach_factory()), warn=False)


def test_tendon_jacobian_points_to_the_cable_side(stomach_factory):
    env = JacobianExploration(stomach_factory(peristalsis_scale=0.0), mode="snapshot")
    env.reset(seed=0)
    j = env.last_jacobian  # rows: C1..C4, M; columns: observation entries
    assert j[0, 1] > 0.1 and j[2, 1] < -0.1  # C1 -> +y, C3 -> -y
    assert j[1, 2] > 0.1 and j[3, 2] < -0.1  # C2 -> +z, C4 -> -z
    assert j[4, 0] > 0.1  # insertion -> +x
    # Actuation entries of the observation move exactly with the command: dO = delta * gain.
    gains = env.unwrapped.action_gains_mm
    np.testing.assert_allclose(np.diag(j[:, 6:11]), shrinkage(0.05) / 0.05 * 0.05 * gains, rtol=1e-5)


def test_snapshot_mode_leaves_physics_bitwise_unchanged(stomach_factory):
    plain = stomach_factory()
    wrapped = JacobianExploration(stomach_factory(), mode="snapshot")
    o1, _ = plain.reset(seed=3)
    o2, _ = wrapped.reset(seed=3)
    np.testing.assert_array_equal(o1, o2[:15])
    rng = np.random.default_rng(0)
    for _ in range(15):
        a = rng.uniform(-0.4, 0.4, 5).astype(np.float32)
        o1, r1, *_ = plain.step(a)
        o2, r2, *_ = wrapped.step(a)
        np.testing.assert_array_equal(o1, o2[:15])
        assert r1 == r2
    np.testing.assert_array_equal(plain.unwrapped.data.qpos, wrapped.unwrapped.data.qpos)
    assert plain.unwrapped.data.time == wrapped.unwrapped.data.time


def test_physical_mode_advances_time_and_undoes_the_command(stomach_factory):
    env = JacobianExploration(stomach_factory())
    env.reset(seed=0)
    base = env.unwrapped
    t_reset = base.data.time
    period = base.probe_substeps * base.physics.sim_cfg.timestep_s
    assert t_reset == pytest.approx(6 * period)  # 5 probes + 1 return move
    a = np.array([0.2, 0.0, 0.0, 0.1, 0.3], np.float32)
    before = base.physics.actuation_mm.copy()
    obs, _, _, _, info = env.step(a)
    np.testing.assert_allclose(base.physics.actuation_mm, before + a * base.action_gains_mm, atol=1e-9)
    np.testing.assert_allclose(obs[6:11], base.physics.actuation_mm, atol=1e-5)
    step_time = base.physics.sim_cfg.substeps * base.physics.sim_cfg.timestep_s
    assert base.data.time == pytest.approx(t_reset + step_time + 6 * period)
    assert info["probe_path_mm"] > 0
    assert info["path_length_mm"] > info["probe_path_mm"]


def test_contacts_excluded_during_probes_and_restored(stomach_factory, monkeypatch):
    import mujoco

    env = JacobianExploration(stomach_factory())
    env.reset(seed=0)
    base = env.unwrapped
    seen = _record_collision_flags(base, monkeypatch)
    env.step(np.zeros(5, np.float32))
    # The RL step itself runs with contacts, the 6 probe moves without.
    assert seen == [False] + [True] * 6
    assert not base.model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT


def test_probe_contact_entries_held(stomach_factory):
    env = JacobianExploration(stomach_factory(peristalsis_scale=0.0), mode="snapshot", probe_contacts=False)
    env.reset(seed=0)
    _drive_into_contact(env)
    np.testing.assert_array_equal(env.last_jacobian[:, 11:15], 0.0)


def test_auto_keeps_collisions_on_when_already_touching(stomach_factory, monkeypatch):
    env = JacobianExploration(stomach_factory(peristalsis_scale=0.0))
    env.reset(seed=0)
    _drive_into_contact(env)
    base = env.unwrapped
    touching_at_probe_start = []
    seen = _record_collision_flags(base, monkeypatch)
    original_probe = base.probe

    def probe_spy(delta, contacts=False):
        if len(seen) == 1:  # first probe of this decision (call 0 was the RL step)
            touching_at_probe_start.append(base.physics.in_contact)
        return original_probe(delta, contacts=contacts)

    monkeypatch.setattr(base, "probe", probe_spy)
    for _ in range(20):  # keep pressing until a decision starts in contact
        seen.clear()
        env.step(np.array([0, 0.4, 0, 0, 0.4], np.float32))
        if touching_at_probe_start[-1]:
            break
    assert touching_at_probe_start[-1], "never in contact at the start of the probes"
    assert seen == [False] * 7  # RL step and all 6 probe moves with collision detection on


def test_vessel_probes_stay_stable():
    env = JacobianExploration(gym.make("JEDP/Vessel-v0"))
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(150):
        _, _, term, trunc, info = env.step(rng.uniform(-0.4, 0.4, 5).astype(np.float32))
        assert not info["sim_unstable"], info.get("unstable_reason")
        assert info["probe_path_mm"] < 500
        if term or trunc:
            env.reset()
