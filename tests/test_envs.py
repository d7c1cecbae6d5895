"""Gymnasium API, determinism, action handling, robustness, the probe interface, target lists, rendering."""

from __future__ import annotations

import itertools
import warnings

import gymnasium as gym
import mujoco
import mujoco.rollout
import numpy as np
import pytest

import jedp
from conftest import STOMACH, VESSEL, action, full_action, make, run
from jedp.anatomies import Stomach, Vessel, get_anatomy
from jedp.envs.targets import load_target_lists, resolve_target_list


# ---------------------------------------------------------------- API checkers
@pytest.mark.parametrize("env_id", [STOMACH, VESSEL])
def test_gymnasium_env_checker(env_id, gl_available):
    from gymnasium.utils.env_checker import check_env

    env = gym.make(env_id)
    with warnings.catch_warnings():
        # "human" rendering without a display only warns; the checker's own advice is not a failure.
        warnings.simplefilter("ignore")
        check_env(env.unwrapped, skip_render_check=not gl_available)
    env.close()


@pytest.mark.parametrize("env_id", [STOMACH, VESSEL])
def test_sb3_env_checker(env_id):
    from stable_baselines3.common.env_checker import check_env

    env = gym.make(env_id)
    with warnings.catch_warnings():
        # SB3 recommends a [-1, 1] action box; the env keeps the paper's +-0.4 on purpose.
        warnings.simplefilter("ignore")
        check_env(env, warn=True, skip_render_check=True)
    env.close()


def test_registered_spaces_and_time_limits():
    for env_id, steps in ((STOMACH, 100), (VESSEL, 150)):
        env = gym.make(env_id)
        assert env.spec.max_episode_steps == steps
        assert env.action_space.shape == (5,) and env.observation_space.shape == (15,)
        np.testing.assert_array_equal(env.action_space.high, np.full(5, 0.4, np.float32))
        obs, info = env.reset(seed=0)
        assert env.observation_space.contains(obs)
        assert {"distance_mm", "target_mm", "is_success", "sim_unstable"} <= set(info)
        for i in range(steps):
            _, _, terminated, truncated, _ = env.step(np.zeros(5, np.float32))
            assert not terminated
            assert truncated == (i == steps - 1)
        env.close()


def test_reward_terms_add_up(stomach):
    stomach.reset(seed=0)
    _, reward, _, _, info = stomach.step(action(C1=0.2, M=0.4))
    terms = info["reward_terms"]
    assert set(terms) == {"progress", "step", "path", "contact", "success"}
    assert reward == pytest.approx(sum(terms.values()))
    assert terms["step"] == -0.05


# ---------------------------------------------------------------- determinism
def rollout(env, seed: int, n: int = 40) -> tuple[np.ndarray, np.ndarray]:
    obs, _ = env.reset(seed=seed)
    actions = np.random.default_rng(7).uniform(-0.4, 0.4, (n, 5)).astype(np.float32)
    observations, rewards = [obs], []
    for a in actions:
        obs, reward, *_ = env.step(a)
        observations.append(obs)
        rewards.append(reward)
    return np.array(observations), np.array(rewards)


@pytest.mark.parametrize("env_id", [STOMACH, VESSEL])
def test_same_seed_same_actions_is_bitwise_reproducible(env_id):
    env_a, env_b = make(env_id), make(env_id)
    obs_a, rew_a = rollout(env_a, seed=123)
    obs_b, rew_b = rollout(env_b, seed=123)
    assert np.array_equal(obs_a, obs_b)
    assert np.array_equal(rew_a, rew_b)
    # And again on a used env: reset(seed) really resets everything.
    obs_c, _ = rollout(env_a, seed=123)
    assert np.array_equal(obs_a, obs_c)
    env_a.close()
    env_b.close()


def test_different_seeds_give_different_peristalsis_phase(stomach):
    phases, walls = [], []
    for seed in (1, 2, 3):
        stomach.reset(seed=seed)
        phases.append(stomach.physics.time_offset_s)
        walls.append(stomach.physics.wall_positions_m())
    assert len(set(phases)) == 3
    assert all(0 <= p < stomach.physics.anatomy.motion_period_s for p in phases)
    assert not np.array_equal(walls[0], walls[1]) and not np.array_equal(walls[1], walls[2])
    stomach.reset(seed=1)
    assert stomach.physics.time_offset_s == phases[0]


def test_target_index_option(stomach):
    for idx in (0, 9):
        _, info = stomach.reset(seed=0, options={"target_index": idx})
        assert info["target_index"] == idx
        np.testing.assert_array_equal(info["target_mm"], stomach.target_positions_mm[idx])
        np.testing.assert_allclose(stomach.model.site_pos[stomach.model.site("target").id], info["target_mm"] * 1e-3)
    with pytest.raises(ValueError, match="target_index"):
        stomach.reset(seed=0, options={"target_index": 10})


# ---------------------------------------------------------------- actions
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_action_raises(stomach, bad):
    stomach.reset(seed=0)
    a = np.zeros(5, np.float32)
    a[2] = bad
    with pytest.raises(ValueError, match="finite"):
        stomach.step(a)
    with pytest.raises(ValueError, match="finite"):
        stomach.probe(a.astype(np.float64))


def test_wrong_action_shape_raises(stomach):
    stomach.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        stomach.step(np.zeros(4, np.float32))


def test_out_of_box_action_is_clipped(stomach):
    big = np.array([1.0, 0.5, -2.0, 0.0, 3.0], np.float32)
    clipped = np.clip(big, -0.4, 0.4)
    stomach.reset(seed=5)
    out_big = [stomach.step(big)[0] for _ in range(3)]
    stomach.reset(seed=5)
    out_clipped = [stomach.step(clipped)[0] for _ in range(3)]
    assert np.array_equal(np.array(out_big), np.array(out_clipped))
    # Commanded actuation: three steps of 0.4 on C1 and C2 (1 mm/unit), none on C3 (pull >= 0), 3 mm insertion.
    np.testing.assert_allclose(out_big[-1][6:11], [1.2, 1.2, 0.0, 0.0, 3.0], atol=1e-6)


def test_extreme_valid_config_stays_finite_and_in_bounds(mujoco_warnings):
    env = gym.make(STOMACH, young_modulus=10000.0, peristalsis_scale=2.0)
    space = env.observation_space
    rng = np.random.default_rng(0)
    patterns = [
        lambda i: full_action(rng.choice([-1.0, 1.0], 5)),  # random sign at full magnitude
        lambda i: full_action(np.array([1, -1, 1, -1, 1]) * (-1) ** i),  # alternating every step
        lambda i: full_action(np.array([1, 1, -1, -1, 1]) * (-1) ** (i // 10)),  # max bend, then reverse
        lambda i: full_action(np.eye(5)[(i // 5) % 4] * 2 - 1),  # one cable at max, the others released
    ]
    obs, _ = env.reset(seed=0)
    resets = unstable = 0
    for i in range(1000):
        a = patterns[(i // 50) % len(patterns)](i)
        obs, reward, terminated, truncated, info = env.step(a)
        assert np.isfinite(obs).all(), f"non-finite observation at step {i}"
        assert np.isfinite(reward)
        assert space.contains(obs), f"observation out of bounds at step {i}: {obs}"
        unstable += info["sim_unstable"]
        if terminated or truncated:
            obs, _ = env.reset()
            resets += 1
    assert unstable == 0, "a valid configuration diverged"
    assert not mujoco_warnings
    assert resets >= 9  # the 100-step time limit
    env.close()


# ---------------------------------------------------------------- instability
def test_unstable_physics_truncates_cleanly(stomach, mujoco_warnings):
    obs, _ = stomach.reset(seed=0)
    run(stomach, action(C1=0.4, M=0.4), 5)
    stomach.data.qvel[:] = 1e30
    obs, reward, terminated, truncated, info = stomach.step(np.zeros(5, np.float32))
    assert truncated is True and terminated is False
    assert info["sim_unstable"] is True
    assert "BADQVEL" in info["unstable_reason"]
    assert any("unstable" in w for w in mujoco_warnings)
    assert reward == 0.0
    assert np.isfinite(obs).all() and stomach.observation_space.contains(obs)
    # A reset brings back a clean episode.
    obs, info = stomach.reset(seed=0)
    assert not info["sim_unstable"]
    obs, _, _, truncated, info = stomach.step(np.zeros(5, np.float32))
    assert not truncated and not info["sim_unstable"]


def test_unstable_probe_is_reported(stomach, mujoco_warnings):
    stomach.reset(seed=0)
    stomach.data.qpos[:] = np.nan
    obs, stable = stomach.probe(np.zeros(5))
    assert stable is False
    assert np.isfinite(obs).all()


# ---------------------------------------------------------------- probe and snapshots
@pytest.fixture
def record_disableflags(monkeypatch):
    """Record ``model.opt.disableflags`` for every MuJoCo substep (the physics runs a control period's
    substeps as one ``mujoco.rollout`` call, so each call stands for ``nstep`` substeps)."""
    seen: list[int] = []
    original = mujoco.rollout.Rollout.rollout

    def spy(self, model, data, *args, nstep, **kwargs):
        seen.extend([int(model[0].opt.disableflags)] * nstep)
        return original(self, model, data, *args, nstep=nstep, **kwargs)

    monkeypatch.setattr(mujoco.rollout.Rollout, "rollout", spy)
    return seen


def test_probe_disables_contacts_and_restores_flags(stomach_still, record_disableflags):
    env = stomach_still
    contact_bit = int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    env.reset(seed=0)
    obs = run(env, action(C1=0.4), 20)  # bent into the cardia wall
    assert obs[14] == 1
    # A pre-existing flag must survive the probe.
    sentinel = int(mujoco.mjtDisableBit.mjDSBL_WARMSTART)
    env.model.opt.disableflags = sentinel
    try:
        record_disableflags.clear()
        t0 = env.data.time
        obs, stable = env.probe(np.array([0.0, 0.0, 0.0, 0.0, 0.1]))
        assert stable
        assert len(record_disableflags) == env.probe_substeps == 4
        assert all(f & contact_bit for f in record_disableflags), "collisions were checked during the probe"
        assert all(f & sentinel for f in record_disableflags)
        assert env.model.opt.disableflags == sentinel
        assert env.data.time == pytest.approx(t0 + 0.02)
        assert obs[14] == 0, "no contact can be seen while collision detection is off"
        assert obs[10] == pytest.approx(0.25)  # 0.1 unit x 2.5 mm, not clipped to the action box
        # With contacts on, the probe sees the wall.
        record_disableflags.clear()
        obs, stable = env.probe(np.zeros(5), contacts=True)
        assert stable and not any(f & contact_bit for f in record_disableflags)
        assert obs[14] == 1
        obs, *_ = env.step(np.zeros(5, np.float32))
        assert obs[14] == 1
    finally:
        env.model.opt.disableflags = 0


def test_probe_restores_flags_when_step_raises(stomach_still, monkeypatch):
    env = stomach_still
    env.reset(seed=0)
    before = int(env.model.opt.disableflags)

    def boom(*args, **kwargs):
        raise RuntimeError("boom")

    monkeypatch.setattr(mujoco.rollout.Rollout, "rollout", boom)
    with pytest.raises(RuntimeError, match="boom"):
        env.probe(np.zeros(5))
    assert env.model.opt.disableflags == before


def test_probe_counts_path_separately(stomach_still):
    env = stomach_still
    env.reset(seed=0)
    _, info = env.reset(seed=0)
    assert info["probe_path_mm"] == 0.0
    env.probe(np.array([0.3, 0.0, 0.0, 0.0, 0.0]))
    _, _, _, _, info = env.step(np.zeros(5, np.float32))
    assert info["probe_path_mm"] > 0.1
    assert info["path_length_mm"] >= info["probe_path_mm"]


# ---------------------------------------------------------------- trajectory length per decision
def _decision_path(env, actions) -> tuple[dict, list[np.ndarray]]:
    _, info = env.reset(seed=0)
    assert info["path_per_decision_mm"] == 0.0
    tips = [info["tip_mm"]]
    for a in actions:
        *_, info = env.step(a)
        tips.append(info["tip_mm"])
    return info, tips


def test_decision_path_of_a_straight_insertion_equals_the_substep_path(stomach_still):
    """At constant speed along a straight line, sampling once per decision loses nothing."""
    from jedp.evaluate.metrics import path_length

    info, tips = _decision_path(stomach_still, [action(M=0.4)] * 30)
    assert info["path_length_mm"] > 25.0
    assert info["path_per_decision_mm"] == pytest.approx(info["path_length_mm"], rel=1e-9)
    assert info["path_per_decision_mm"] == pytest.approx(path_length(np.array(tips)), rel=1e-12)


def test_decision_path_of_an_oscillation_is_shorter(stomach_still):
    """Swinging back and forth: the tip's motion within a decision (overshoot, ringing) is only in the
    substep sum; one sample per decision sees the chords."""
    from jedp.evaluate.metrics import path_length

    swing = [action(C1=0.4 if (k // 3) % 2 == 0 else -0.4, M=0.1) for k in range(30)]
    info, tips = _decision_path(stomach_still, swing)
    assert info["path_per_decision_mm"] == pytest.approx(path_length(np.array(tips)), rel=1e-12)
    assert info["path_per_decision_mm"] < info["path_length_mm"] - 0.05
    assert info["path_per_decision_mm"] > 0.9 * info["path_length_mm"]


def test_probe_is_not_a_decision(stomach_still):
    """An env-level probe moves the tip (substep path) but is not sampled on its own."""
    env = stomach_still
    _, info = env.reset(seed=0)
    start = info["tip_mm"]
    env.probe(np.array([0.4, 0.0, 0.0, 0.0, 0.0]))
    env.probe(np.array([-0.4, 0.0, 0.0, 0.0, 0.0]))
    assert env.path_per_decision_mm == 0.0 < env.probe_path_mm
    *_, info = env.step(np.zeros(5, np.float32))
    # One segment: from the reset position straight to the tip after the step.
    assert info["path_per_decision_mm"] == pytest.approx(np.linalg.norm(info["tip_mm"] - start), rel=1e-12)
    assert info["path_per_decision_mm"] < 0.5 * info["probe_path_mm"]


def test_save_restore_keeps_the_decision_path(stomach):
    env = stomach
    env.reset(seed=2)
    env.step(action(C2=0.3, M=0.4))
    snap = env.save_state()
    *_, first = env.step(action(C1=0.4, M=0.4))
    env.reset(seed=5)
    env.restore_state(snap)
    *_, second = env.step(action(C1=0.4, M=0.4))
    assert first["path_per_decision_mm"] == second["path_per_decision_mm"] > 0


def test_save_restore_continuation_is_bitwise_identical(stomach):
    env = stomach
    rng = np.random.default_rng(11)
    env.reset(seed=4)
    for a in rng.uniform(-0.4, 0.4, (15, 5)).astype(np.float32):
        env.step(a)
    snap = env.save_state()
    actions = rng.uniform(-0.4, 0.4, (25, 5)).astype(np.float32)

    def continuation():
        out, rewards, infos = [], [], []
        for i, a in enumerate(actions):
            if i == 10:
                env.probe(np.array([0.05, -0.05, 0.0, 0.0, 0.05]))
            obs, reward, _, _, info = env.step(a)
            out.append(obs)
            rewards.append(reward)
            infos.append((info["distance_mm"], info["path_length_mm"], info["probe_path_mm"], info["sim_time_s"]))
        return np.array(out), np.array(rewards), infos

    first = continuation()
    env.restore_state(snap)
    second = continuation()
    assert np.array_equal(first[0], second[0])
    assert np.array_equal(first[1], second[1])
    assert first[2] == second[2]
    # Restoring also works after the env was reset to another episode (other phase, other state).
    env.reset(seed=99)
    env.restore_state(snap)
    third = continuation()
    assert np.array_equal(first[0], third[0])
    np.testing.assert_array_equal(env.observation(), first[0][-1])


# ---------------------------------------------------------------- target lists
@pytest.mark.parametrize(("anatomy", "min_sep"), [("stomach", 7.0), ("vessel", 3.0)])
def test_target_lists(anatomy, min_sep):
    lists = load_target_lists(get_anatomy(anatomy).targets_path())
    assert set(lists) == {"A", "B"}
    assert len(lists["A"]) == 10 and len(lists["B"]) == 10
    assert get_anatomy(anatomy).min_target_separation_mm == min_sep
    a = np.array([t.position_mm for t in lists["A"]])
    b = np.array([t.position_mm for t in lists["B"]])
    cross = np.linalg.norm(b[:, None, :] - a[None, :, :], axis=-1)
    assert cross.min() >= min_sep, f"a B target lies {cross.min():.2f} mm from an A target"
    every = np.concatenate([a, b])
    for p, q in itertools.combinations(range(len(every)), 2):
        assert np.linalg.norm(every[p] - every[q]) >= min_sep
    anat = Stomach() if anatomy == "stomach" else Vessel()
    for t in lists["A"] + lists["B"]:
        assert len(t.actuation_mm) == 5
        zones = [z for z in anat.green_zones if z.contains(np.array(t.position_mm))]
        assert zones, f"target {t.position_mm} lies outside every green zone"
        if anatomy == "vessel":
            assert t.branch in ("upper", "lower")
            assert anat.branch_of(np.array(t.position_mm)) == t.branch
            assert any(z.branch == t.branch for z in zones)
        else:
            assert t.branch is None
    if anatomy == "vessel":
        for key in ("A", "B"):
            assert {t.branch for t in lists[key]} == {"upper", "lower"}


def test_target_list_selection():
    pos_a, branches = resolve_target_list("A", get_anatomy("vessel").targets_path())
    assert pos_a.shape == (10, 3) and len(branches) == 10
    pos_b, _ = resolve_target_list("targetlist_b", get_anatomy("vessel").targets_path())
    assert not np.array_equal(pos_a, pos_b)
    explicit, labels = resolve_target_list([[50.0, 0.0, -5.0]], get_anatomy("stomach").targets_path())
    assert explicit.shape == (1, 3) and labels == [None]
    for bad in ("C", [[1.0, 2.0]], [[np.nan, 0.0, 0.0]]):
        with pytest.raises(ValueError):
            resolve_target_list(bad, get_anatomy("stomach").targets_path())


def test_env_uses_the_selected_target_list():
    env_b = make(STOMACH, target_list="B")
    expected = [t.position_mm for t in load_target_lists(get_anatomy("stomach").targets_path())["B"]]
    np.testing.assert_array_equal(env_b.target_positions_mm, np.array(expected))
    env_b.close()


# ---------------------------------------------------------------- invalid env arguments
@pytest.mark.parametrize(
    ("env_id", "kwargs"),
    [
        (STOMACH, dict(young_modulus=-1.0)),
        (VESSEL, dict(young_modulus=-1.0)),
        (STOMACH, dict(poisson_ratio=0.6)),
        (STOMACH, dict(target_list="C")),
        (VESSEL, dict(target_list="C")),
        (STOMACH, dict(peristalsis_scale=-1.0)),
        (VESSEL, dict(peristalsis_scale=-1.0)),
        (STOMACH, dict(tendon_gain_mm=0.0)),
        (STOMACH, dict(insertion_gain_mm=float("nan"))),
        (STOMACH, dict(render_mode="bogus")),
    ],
)
def test_invalid_env_arguments(env_id, kwargs):
    with pytest.raises(ValueError):
        gym.make(env_id, **kwargs)


# ---------------------------------------------------------------- rendering
@pytest.mark.render
def test_rgb_array_rendering(gl_available):
    if not gl_available:
        pytest.skip("no offscreen OpenGL context (EGL/OSMesa) on this machine")
    env = gym.make(STOMACH, render_mode="rgb_array", width=96, height=72)
    env.reset(seed=0)
    try:
        img = env.render()
    except Exception as exc:  # pragma: no cover - depends on the GL stack
        env.close()
        pytest.skip(f"renderer unavailable: {exc}")
    assert isinstance(img, np.ndarray)
    assert img.shape == (72, 96, 3) and img.dtype == np.uint8
    assert img.std() > 1.0, "the image is (nearly) constant"
    # The scene changes when the robot bends.
    run(env.unwrapped, action(C2=0.4), 15)
    assert not np.array_equal(env.render(), img)
    top = env.unwrapped.render_rgb(camera="top")
    assert top.shape == img.shape and not np.array_equal(top, img)
    env.close()


_RENDER_AFTER_MUJOCO_IMPORT = """
import mujoco  # imported before jedp, as any script that uses mujoco directly may do
import gymnasium as gym
import jedp

env = gym.make("JEDP/Stomach-v0", render_mode="rgb_array", width=32, height=24)
env.reset(seed=0)
assert env.render().shape == (24, 32, 3)
"""


@pytest.mark.render
def test_headless_rendering_does_not_depend_on_import_order(gl_available, tmp_path):
    """``import jedp`` selects a headless GL backend when there is no display, but MuJoCo reads
    ``MUJOCO_GL`` when ``mujoco`` is imported: a script that imports mujoco first must still render."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    if not gl_available:
        pytest.skip("no offscreen OpenGL context (EGL/OSMesa) on this machine")
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "MUJOCO_GL", "PYOPENGL_PLATFORM")}
    src = str(Path(jedp.__file__).resolve().parents[1])
    env["PYTHONPATH"] = os.pathsep.join([src, env.get("PYTHONPATH", "")])
    proc = subprocess.run(
        [sys.executable, "-c", _RENDER_AFTER_MUJOCO_IMPORT],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
