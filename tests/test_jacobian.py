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


#: Bend hard towards +z without inserting: the bending section presses on the wall near the entry. (Bending
#: while inserting never reaches the wide lumen's wall in physical mode; it only did while the probes' return
#: move cycled the command at the limits, 6 -> 5.95 mm and 50 -> 49.875 mm, and shook the robot into it.)
_PRESS = np.array([0, 0.4, 0, 0, 0], np.float32)


def _drive_into_contact(env, max_steps: int = 80) -> np.ndarray:
    """Bend hard towards +z until the robot touches the wall; return the last observation."""
    for _ in range(max_steps):
        obs, *_ = env.step(_PRESS)
        if obs[14] > 0:
            return obs
    raise AssertionError("the robot never touched the wall")


def _record_collision_flags(base, monkeypatch) -> list[bool]:
    """Spy on the physics' stepping: one entry per control or probe period (a batched probing is one call
    of several periods), True when collision detection was off."""
    import mujoco

    seen: list[bool] = []
    step, step_increments = base.physics.step, base.physics.step_increments

    def off() -> bool:
        return bool(base.model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT)

    def spy(n=None):
        seen.append(off())
        return step(n)

    def spy_increments(increments, n):
        seen.extend([off()] * len(increments))
        return step_increments(increments, n)

    monkeypatch.setattr(base.physics, "step", spy)
    monkeypatch.setattr(base.physics, "step_increments", spy_increments)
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
        env.step(_PRESS)
        if touching_at_probe_start[-1]:
            break
    assert touching_at_probe_start[-1], "never in contact at the start of the probes"
    assert seen == [False] * 7  # RL step and all 6 probe moves with collision detection on


@pytest.mark.parametrize("env_id", ["JEDP/Vessel-v0", "JEDP/Vessel-v1"])
def test_vessel_probes_stay_stable(env_id):
    env = JacobianExploration(gym.make(env_id))
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(150):
        _, _, term, trunc, info = env.step(rng.uniform(-0.4, 0.4, 5).astype(np.float32))
        assert not info["sim_unstable"], info.get("unstable_reason")
        assert info["probe_path_mm"] < 500
        if term or trunc:
            env.reset()


# ---------------------------------------------------------------- probes at the actuator limits
_NAMES = ("C1", "C2", "C3", "C4", "M")


def _drive_to(env, dof: int, command_mm: float, insertion_mm: float = 0.0) -> list[np.ndarray]:
    """Step the wrapped env until DOF ``dof`` is commanded to ``command_mm`` (and M to ``insertion_mm``),
    checking after every step that the commanded actuation is exactly what the policy set (to 1e-12)."""
    base = env.unwrapped
    gains = base.action_gains_mm
    low, high = base.actuation_limits_mm
    goal = np.zeros(5)
    goal[dof] = command_mm
    if dof != 4:
        goal[4] = insertion_mm
    commands = []
    for _ in range(200):
        before = base.physics.actuation_mm.copy()
        if np.array_equal(before, goal):
            break
        a = np.clip((goal - before) / gains, -0.4, 0.4).astype(np.float32)
        env.step(a)
        # The env's own arithmetic: the action, in float64 and clipped to the box, is integrated and clipped.
        expected = np.clip(before + np.clip(a.astype(np.float64), -0.4, 0.4) * gains, low, high)
        np.testing.assert_allclose(base.physics.actuation_mm, expected, rtol=0, atol=1e-12)
        commands.append(base.physics.actuation_mm.copy())
        if np.abs(base.physics.actuation_mm - goal).max() < 1e-9:
            break
    np.testing.assert_allclose(base.physics.actuation_mm, goal, atol=1e-9)
    return commands


@pytest.mark.parametrize("mode", ["physical", "snapshot"])
@pytest.mark.parametrize(("dof", "command"), [(0, 6.0), (0, 5.98), (4, 50.0), (4, 49.9)])
def test_probes_at_the_upper_limit_keep_the_policy_command(stomach_factory, mode, dof, command):
    """At (or within delta of) an upper limit the +delta probe would be clipped and the -delta return would
    pull the command below what the policy set (C1 6 -> 5.95 mm, M 50 -> 49.875 mm before the fix)."""
    env = JacobianExploration(stomach_factory(peristalsis_scale=0.0), mode=mode)
    env.reset(seed=0, options={"target_index": 0})
    base = env.unwrapped
    assert base.actuation_limits_mm[1][dof] == (6.0 if dof < 4 else 50.0)
    _drive_to(env, dof, command, insertion_mm=14.0)
    for _ in range(3):  # holding the command: every decision's probes must leave it exactly in place
        before = base.physics.actuation_mm.copy()
        obs, *_ = env.step(np.zeros(5, np.float32))
        np.testing.assert_allclose(base.physics.actuation_mm, before, rtol=0, atol=1e-12)
        np.testing.assert_allclose(obs[6:11], before, atol=1e-5)
    expected = np.full(5, env.delta)
    expected[dof] = -env.delta  # the feasible direction
    np.testing.assert_array_equal(np.diag(env.d_actions), expected)
    np.testing.assert_array_equal(env.d_actions, np.diag(expected))
    # The actuation entry of the column is the command's real change, as away from the limits.
    gains = base.action_gains_mm
    assert env.last_jacobian[dof, 6 + dof] == pytest.approx(shrinkage(0.05) * gains[dof], rel=1e-5)


def test_probe_at_reset_in_a_range_narrower_than_a_probe(stomach_factory):
    """A cable range of 0.03 mm < delta * gain: the probe goes by what the clip lets through, and the
    command after reset is still zero."""
    from jedp.sim import RobotConfig

    env = JacobianExploration(stomach_factory(robot=RobotConfig(insertion_max_mm=50.0, cable_max_mm=0.03)))
    env.reset(seed=0)
    base = env.unwrapped
    np.testing.assert_array_equal(base.physics.actuation_mm, np.zeros(5))
    gains = base.action_gains_mm
    np.testing.assert_allclose(np.diag(env.d_actions)[:4], 0.03 / gains[:4])
    assert env.d_actions[4, 4] == env.delta
    env.step(np.array([0.4, 0, 0, 0, 0.4], np.float32))
    np.testing.assert_allclose(base.physics.actuation_mm, [0.03, 0, 0, 0, 1.0], rtol=0, atol=1e-12)


@pytest.mark.parametrize(("dof", "below", "limit"), [(0, 5.95, 6.0), (4, 49.875, 50.0)])
def test_column_at_the_upper_limit_matches_the_column_just_below(stomach_factory, dof, below, limit):
    """Snapshot mode (no probe drift): the -delta column at the limit estimates what the +delta column just
    below it does over the same actuation interval; a clipped probe gave a column of ~0 (pure drift)."""

    def column(command: float) -> np.ndarray:
        env = JacobianExploration(stomach_factory(peristalsis_scale=0.0), mode="snapshot")
        env.reset(seed=0, options={"target_index": 0})
        _drive_to(env, dof, command, insertion_mm=14.0)
        for _ in range(10):
            env.step(np.zeros(5, np.float32))
        assert env.d_actions[dof, dof] == (env.delta if command == below else -env.delta)
        return env.last_jacobian[dof].astype(np.float64)

    j_below, j_limit = column(below), column(limit)
    # Tip velocity and actuation entries: the tip position moves little in one 20 ms probe, so its entries
    # are dominated by the robot's own motion (which enters with the probe's sign).
    sl = slice(3, 11)
    big = np.abs(j_below[sl]) > 0.2 * np.abs(j_below[sl]).max()
    np.testing.assert_array_equal(np.sign(j_limit[sl][big]), np.sign(j_below[sl][big]))
    ratio = np.linalg.norm(j_limit[sl]) / np.linalg.norm(j_below[sl])
    assert 0.7 < ratio < 1.4, (j_below, j_limit)
    cos = j_limit[sl] @ j_below[sl] / (np.linalg.norm(j_limit[sl]) * np.linalg.norm(j_below[sl]))
    assert cos > 0.95, (j_below, j_limit)


@pytest.mark.parametrize("mode", ["physical", "snapshot"])
def test_probes_away_from_the_limits_are_the_nominal_ones(stomach_factory, monkeypatch, mode):
    """Away from the upper limits the probes are exactly those of the code before the limit fix (+delta per
    DOF, then -delta on every DOF in physical mode): the same calls with the same arguments, so the
    rollout is bitwise what it was. Commands come near the limits (C1 5.9 mm, M 49.875 mm, a probe short)."""
    env = JacobianExploration(stomach_factory(), mode=mode)
    env.reset(seed=3)
    base = env.unwrapped
    calls: list[np.ndarray] = []
    probe, probe_sequence = base.probe, base.probe_sequence
    in_sequence: list[bool] = []

    def spy(delta, contacts=False):
        if not in_sequence:  # a sequence probing one by one is already recorded
            calls.append(np.array(delta, copy=True))
        return probe(delta, contacts=contacts)

    def spy_sequence(deltas, contacts=False):
        calls.extend(np.array(d, copy=True) for d in deltas)
        in_sequence.append(True)
        try:
            return probe_sequence(deltas, contacts=contacts)
        finally:
            in_sequence.pop()

    monkeypatch.setattr(base, "probe", spy)
    monkeypatch.setattr(base, "probe_sequence", spy_sequence)
    rng = np.random.default_rng(11)
    near = np.array([5.9, 0.0, 0.0, 0.0, 49.8])  # +delta still fits: 5.95 <= 6, 49.925 <= 50
    nominal = [0.05 * np.eye(5)[i] for i in range(5)] + ([-0.05 * np.ones(5)] if mode == "physical" else [])
    for k in range(80):
        if k < 20:
            a = rng.uniform(-0.4, 0.4, 5).astype(np.float32)
        else:  # then towards the limits, and hold there
            a = np.clip((near - base.physics.actuation_mm) / base.action_gains_mm, -0.4, 0.4).astype(np.float32)
        calls.clear()
        env.step(a)
        assert (base.physics.actuation_mm + 0.05 * base.action_gains_mm <= base.actuation_limits_mm[1]).all()
        assert len(calls) == len(nominal)
        for got, want in zip(calls, nominal, strict=True):
            np.testing.assert_array_equal(got, want)
        np.testing.assert_array_equal(env.d_actions, 0.05 * np.eye(5))
    np.testing.assert_allclose(base.physics.actuation_mm, near, atol=1e-6)  # a probe's width below the limits


# ---------------------------------------------------------------- trajectory length per decision
def test_probes_add_to_the_substep_path_but_not_to_the_decision_path(stomach_factory):
    from jedp.evaluate.metrics import path_length

    env = JacobianExploration(stomach_factory(peristalsis_scale=0.0))
    plain = stomach_factory(peristalsis_scale=0.0)
    for act in (np.zeros(5, np.float32), np.array([0, 0, 0, 0, 0.4], np.float32)):
        _, info = env.reset(seed=0)
        _, plain_info = plain.reset(seed=0)
        assert info["path_per_decision_mm"] == 0.0
        tips = [info["tip_mm"]]
        for _ in range(20):
            *_, info = env.step(act)
            *_, plain_info = plain.step(act)
            tips.append(info["tip_mm"])
        # One sample per decision: the tip after reset and after each step; the probes in between are not.
        assert info["path_per_decision_mm"] == pytest.approx(path_length(np.array(tips)), rel=1e-12)
        assert info["probe_path_mm"] > 5.0
        assert info["path_length_mm"] > info["probe_path_mm"]
        if not act.any():  # probes back and forth around a resting robot: TL grows, TL_decision hardly
            assert info["path_per_decision_mm"] < 0.02 * info["probe_path_mm"]
        else:  # the probes' share is in TL only: per decision, the wrapped and the plain robot go alike
            assert info["path_per_decision_mm"] == pytest.approx(plain_info["path_per_decision_mm"], rel=0.02)
            assert info["path_length_mm"] > plain_info["path_length_mm"] + 0.9 * info["probe_path_mm"]


def test_snapshot_probes_leave_both_path_lengths_alone(stomach_factory):
    plain = stomach_factory()
    wrapped = JacobianExploration(stomach_factory(), mode="snapshot")
    plain.reset(seed=5)
    wrapped.reset(seed=5)
    rng = np.random.default_rng(1)
    for _ in range(10):
        a = rng.uniform(-0.4, 0.4, 5).astype(np.float32)
        *_, i1 = plain.step(a)
        *_, i2 = wrapped.step(a)
        assert i1["path_length_mm"] == i2["path_length_mm"]
        assert i1["path_per_decision_mm"] == i2["path_per_decision_mm"] > 0
