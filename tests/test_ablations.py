"""The JEDP ablations: drift-corrected J, adaptive exploration, the paper-literal absolute observation, and
their registered methods (jedp-drift, jedp-adaptive, jedp-oracle, ppo-absolute, jedp-absolute)."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import yaml

import jedp  # noqa: F401  (registers the env ids)
from jedp.envs import AnatomyEnv
from jedp.envs.layout import ABSOLUTE_OBS_LAYOUT, OBS_LAYOUT
from jedp.jacobian import JacobianExploration, augmented_dim, estimate_jacobian, shrinkage
from jedp.jacobian.wrapper import DEFAULT_THRESHOLD_MM
from jedp.methods import METHODS, get_method
from jedp.methods.registry import default_study_methods

STOMACH = "JEDP/Stomach-v0"
STOMACH_V1 = "JEDP/Stomach-v1"
ABLATIONS = (
    "jedp-drift",
    "jedp-adaptive",
    "jedp-oracle",
    "jedp-rr",
    "jedp-residual",
    "jedp-loop",
    "ppo-noise",
    "ppo-absolute",
    "jedp-absolute",
)


def _random_actions(n: int, seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    acts = rng.uniform(-0.3, 0.3, (n, 5)).astype(np.float32)
    acts[:, 4] = np.abs(acts[:, 4])  # keep inserting: the tip travels
    return list(acts)


def _jacobian_here(wrapper: JacobianExploration, obs: np.ndarray) -> np.ndarray:
    """The J ``wrapper`` would estimate from the current state, which is restored afterwards."""
    base = wrapper.env.unwrapped
    snap = base.save_state()
    d_obs, _, ok = wrapper.probe_observation_changes(obs)
    base.restore_state(snap)
    assert ok
    return estimate_jacobian(wrapper.d_actions, d_obs, wrapper.ridge)


def _rollout(env: gym.Env, actions, seed: int = 3):
    obs, info = env.reset(seed=seed)
    observations, rewards, infos = [obs], [], [info]
    for a in actions:
        obs, reward, terminated, truncated, info = env.step(a)
        observations.append(obs)
        rewards.append(reward)
        infos.append(info)
        if terminated or truncated:
            break
    return np.stack(observations), np.array(rewards), infos


def _stack(env: gym.Env) -> list[gym.Env]:
    """The env and every env it wraps, outermost first."""
    out = [env]
    while isinstance(out[-1], gym.Wrapper):
        out.append(out[-1].env)
    return out


# ---------------------------------------------------------------- drift-corrected J
class _GlidingTargetEnv(AnatomyEnv):
    """Stomach-v0 (motionless at rest) with its target gliding at a constant velocity: the tip - target
    observation then drifts by exactly ``-VELOCITY * t`` while no action and no body moves. A controlled
    drift, independent of how an anatomy's motion happens to load the robot."""

    VELOCITY_MM_S = np.array([10.0, -5.0, 5.0])

    def __init__(self, **kwargs) -> None:
        super().__init__("stomach", **kwargs)

    def _select_target(self, idx: int) -> None:
        self.target_index = idx
        self._anchor = "gliding"  # not None: the env updates the target before every observation
        self._update_target()

    def _update_target(self, end=None) -> None:
        rest = self.target_positions_mm[self.target_index]
        self._target = rest + self.VELOCITY_MM_S * (self.physics.data.time if end is None else end.time)


def test_drift_correction_removes_a_pure_drift_from_the_physical_jacobian():
    """The robot at rest in Stomach-v0, the target gliding: every plain physical probe's column carries the
    target's motion over one probe period (the same in every row of the tip J), the corrected J does not and
    equals the J probed with the target at rest."""
    gliding, still = _GlidingTargetEnv(), AnatomyEnv("stomach")
    obs_g, _ = gliding.reset(seed=0)
    obs_s, _ = still.reset(seed=0)
    j_plain = _jacobian_here(JacobianExploration(gliding, features="tip"), obs_g)
    j_corr = _jacobian_here(JacobianExploration(gliding, features="tip", drift_correction=True), obs_g)
    j_robot = _jacobian_here(JacobianExploration(still, features="tip"), obs_s)
    w = JacobianExploration(still, features="tip")
    period = still.probe_substeps * still.physics.sim_cfg.timestep_s
    drift_j = w.delta / (w.delta**2 + w.ridge) * (-gliding.VELOCITY_MM_S * period)  # J's error per row
    np.testing.assert_allclose(j_plain - j_robot, np.tile(drift_j, (5, 1)), atol=1e-3)
    np.testing.assert_allclose(j_corr, j_robot, atol=1e-3)
    assert np.linalg.norm(j_plain - j_robot) > 100 * np.linalg.norm(j_corr - j_robot)


def test_snapshot_drift_correction_subtracts_the_reference_probe_from_every_column():
    """In snapshot mode every probe starts from the same state, so the plain J minus the corrected one is the
    reference probe's change, the same in every row: delta / (delta^2 + ridge) * drift (a moving v1 scene)."""
    env = gym.make(STOMACH_V1)
    plain = JacobianExploration(env, mode="snapshot")
    corrected = JacobianExploration(env, mode="snapshot", drift_correction=True)
    obs, _ = env.reset(seed=0)
    for a in _random_actions(3):
        obs, *_ = env.step(a)
    j_plain, j_corr = _jacobian_here(plain, obs), _jacobian_here(corrected, obs)
    drift = corrected.last_drift
    assert np.linalg.norm(drift[OBS_LAYOUT.slice("tip")]) > 1e-3  # the body moves the tip over 20 ms
    assert not plain.last_drift.any()
    gain = plain.delta / (plain.delta**2 + plain.ridge)
    np.testing.assert_allclose(j_plain - j_corr, np.tile(gain * drift, (5, 1)), rtol=1e-9, atol=1e-9)
    env.close()


def test_drift_correction_changes_nothing_where_nothing_moves():
    env = gym.make(STOMACH, peristalsis_scale=0.0)
    obs, _ = env.reset(seed=0)
    for mode in ("snapshot", "physical"):
        plain = JacobianExploration(env, mode=mode)
        corrected = JacobianExploration(env, mode=mode, drift_correction=True)
        np.testing.assert_array_equal(_jacobian_here(plain, obs), _jacobian_here(corrected, obs))
        assert not corrected.last_drift.any()
    env.close()


def test_physical_drift_correction_costs_one_probe_period_and_keeps_the_command():
    runs = {}
    for drift in (False, True):
        env = JacobianExploration(gym.make(STOMACH_V1), drift_correction=drift)
        obs, info = env.reset(seed=0)
        base = env.unwrapped
        a = np.array([0.2, 0.0, 0.0, 0.1, 0.3], np.float32)
        before = base.physics.actuation_mm.copy()
        obs, _, _, _, info = env.step(a)
        np.testing.assert_allclose(base.physics.actuation_mm, before + a * base.action_gains_mm, atol=1e-9)
        runs[drift] = (base.data.time, info["probe_path_mm"], obs)
        env.close()
    period = base.probe_substeps * base.physics.sim_cfg.timestep_s
    assert runs[True][0] == pytest.approx(runs[False][0] + 2 * period)  # one reference probe per decision
    assert runs[True][1] > runs[False][1]
    assert not np.array_equal(runs[True][2][15:], runs[False][2][15:])


def test_drift_correction_is_off_by_default_and_recorded_in_the_spec():
    env = JacobianExploration(gym.make(STOMACH))
    assert env.drift_correction is False and env.exploration == "every_step"
    wrapped = JacobianExploration(gym.make(STOMACH), drift_correction=True)
    assert wrapped.spec.additional_wrappers[-1].kwargs["drift_correction"] is True
    rebuilt = gym.make(wrapped.spec)
    assert isinstance(rebuilt, JacobianExploration) and rebuilt.drift_correction
    with pytest.raises(ValueError, match="drift_correction"):
        JacobianExploration(gym.make(STOMACH), drift_correction="yes")


# ---------------------------------------------------------------- adaptive exploration
@pytest.mark.parametrize("env_id", [STOMACH, STOMACH_V1])
def test_adaptive_with_threshold_zero_is_the_every_step_wrapper(env_id):
    actions = _random_actions(40)
    plain = _rollout(JacobianExploration(gym.make(env_id)), actions)
    adaptive = _rollout(JacobianExploration(gym.make(env_id), exploration="adaptive", threshold_mm=0.0), actions)
    np.testing.assert_array_equal(plain[0], adaptive[0])
    np.testing.assert_array_equal(plain[1], adaptive[1])
    assert all(info["probed"] for info in adaptive[2])
    assert [i["probe_path_mm"] for i in plain[2]] == [i["probe_path_mm"] for i in adaptive[2]]
    assert adaptive[2][-1]["probe_share"] == 1.0
    # The miss was computed (and was above 0) at every step, yet did not change the rollout.
    assert all(i["prediction_miss_mm"] > 0 for i in adaptive[2][1:])


def test_adaptive_with_a_huge_threshold_probes_only_at_reset_and_updates_j_by_broyden():
    env = JacobianExploration(gym.make(STOMACH), exploration="adaptive", threshold_mm=1e9, broyden_alpha=1.0)
    base = env.unwrapped
    obs, info = env.reset(seed=3)
    assert info["probed"]
    probe_path = info["probe_path_mm"]
    assert probe_path > 0
    s = shrinkage(env.delta, env.ridge)
    n = len(OBS_LAYOUT.names)
    for k, a in enumerate(_random_actions(12)):
        cmd, prev = base.physics.actuation_mm.copy(), obs
        obs, _, _, _, info = env.step(a)
        assert not info["probed"]
        assert info["probe_path_mm"] == probe_path  # no probe moved the robot
        assert info["probe_share"] == pytest.approx(1 / (k + 2))
        # The observation is the step's own (no probes, no return move) ...
        np.testing.assert_array_equal(obs[:n], base.observation())
        # ... and J was updated to explain the step: with alpha = 1, da^T J_ls == dO (J_ls = J / shrinkage).
        d_a = (base.physics.actuation_mm - cmd) / base.action_gains_mm
        j_ls = obs[n:].reshape(5, n).astype(np.float64) / s
        d_o = obs[:n].astype(np.float64) - prev[:n]
        np.testing.assert_allclose(d_a @ j_ls, d_o, rtol=1e-4, atol=2e-3)
    env.close()


def test_adaptive_probes_when_the_miss_reaches_the_threshold_and_reports_the_share(record_property):
    env = JacobianExploration(gym.make(STOMACH), exploration="adaptive")
    assert env.threshold_mm == DEFAULT_THRESHOLD_MM == 0.5
    decisions, probed, misses = 0, [], []
    for ep in range(2):
        infos = _rollout(env, _random_actions(100, seed=ep), seed=ep)[2]
        assert infos[0]["probed"] and "prediction_miss_mm" not in infos[0]  # an episode starts probed
        assert infos[-1]["probe_share"] == pytest.approx(np.mean([i["probed"] for i in infos]))
        decisions += len(infos)
        probed += [i["probed"] for i in infos[1:]]
        misses += [i["prediction_miss_mm"] for i in infos[1:]]
    probed, misses = np.array(probed), np.array(misses)
    assert (misses[probed] >= 0.5).all() and (misses[~probed] < 0.5).all()
    share = (probed.sum() + 2) / decisions
    record_property("adaptive_probe_share", share)
    print(f"adaptive exploration (0.5 mm) on {STOMACH}, random actions: {share:.0%} of the decisions probed")
    assert 0.05 < share < 0.9  # it both keeps J and probes again
    env.close()


def test_adaptive_arguments_are_validated():
    for kwargs in ({"exploration": "sometimes"}, {"threshold_mm": -1.0}, {"broyden_alpha": 0.0}):
        with pytest.raises(ValueError, match=next(iter(kwargs))):
            JacobianExploration(gym.make(STOMACH), **kwargs)


def test_broyden_update_is_shared_with_the_model_less_controller():
    from jedp.controllers import model_less
    from jedp.jacobian import broyden

    assert model_less.broyden_update is broyden.broyden_update


# ---------------------------------------------------------------- the absolute observation
def test_absolute_observation_is_tip_and_target_then_the_relative_rest():
    actions = _random_actions(20)
    rel_env, abs_env = gym.make(STOMACH_V1), gym.make(STOMACH_V1, observation="absolute")
    assert rel_env.observation_space.shape == (15,) and rel_env.unwrapped.layout is OBS_LAYOUT
    assert abs_env.observation_space.shape == (18,) and abs_env.unwrapped.layout is ABSOLUTE_OBS_LAYOUT
    rel, rel_r, rel_info = _rollout(rel_env, actions)
    ab, ab_r, ab_info = _rollout(abs_env, actions)
    assert ab.shape == (len(rel), 18)
    np.testing.assert_array_equal(ab_r, rel_r)  # the observation does not change the dynamics
    for o, info in zip(ab, ab_info, strict=True):
        assert abs_env.observation_space.contains(o)
        np.testing.assert_array_equal(o[:3], info["tip_mm"].astype(np.float32))
        np.testing.assert_array_equal(o[3:6], info["target_mm"].astype(np.float32))
    np.testing.assert_array_equal(ab[:, 6:], rel[:, 3:])
    # The relative default is unchanged: tip - target.
    for o, info in zip(rel, rel_info, strict=True):
        np.testing.assert_array_equal(o[:3], (info["tip_mm"] - info["target_mm"]).astype(np.float32))
    assert len({tuple(i["target_mm"]) for i in ab_info}) > 1  # v1's wall target moves: a real test of 3-5
    with pytest.raises(ValueError, match="observation must be one of"):
        gym.make(STOMACH, observation="camera")


def test_jacobian_over_the_absolute_observation():
    """Over a fixed target (Stomach-v0) J's target rows are exactly zero and its tip rows are the relative J's;
    over a wall target (Stomach-v1) the relative tip rows are the absolute tip rows minus the target rows."""
    for env_id, fixed in ((STOMACH, True), (STOMACH_V1, False)):
        actions = _random_actions(6)
        rel = _rollout(JacobianExploration(gym.make(env_id)), actions)[0]
        ab_env = JacobianExploration(gym.make(env_id, observation="absolute"))
        assert ab_env.observation_space.shape == (augmented_dim("all", ABSOLUTE_OBS_LAYOUT),) == (108,)
        ab = _rollout(ab_env, actions)[0]
        j_rel, j_abs = rel[:, 15:].reshape(-1, 5, 15), ab[:, 18:].reshape(-1, 5, 18)
        np.testing.assert_array_equal(ab[:, 6:18], rel[:, 3:15])  # the same rollout
        if fixed:
            assert not j_abs[:, :, 3:6].any()
            np.testing.assert_allclose(j_abs[:, :, :3], j_rel[:, :, :3], atol=2e-3)
        else:
            assert np.abs(j_abs[:, :, 3:6]).max() > 1e-2
        np.testing.assert_allclose(j_abs[:, :, :3] - j_abs[:, :, 3:6], j_rel[:, :, :3], atol=2e-3)
        np.testing.assert_allclose(j_abs[:, :, 6:], j_rel[:, :, 3:], rtol=1e-5, atol=1e-3)
        tip = JacobianExploration(gym.make(env_id, observation="absolute"), features="tip")
        assert tip.observation_space.shape == (18 + 15,)
        tip_obs = _rollout(tip, actions)[0]
        np.testing.assert_allclose(tip_obs[:, 18:].reshape(-1, 5, 3), j_abs[:, :, :3], atol=1e-4)


def test_noise_control_is_the_plain_observation_plus_seeded_fresh_noise():
    """``ppo-noise``: the plain env's 15 entries step for step, then 75 N(0, 1) values, new at every
    observation and the same for the same reset seed."""
    actions = _random_actions(6, seed=2)
    plain, _, _ = _rollout(gym.make(STOMACH), actions)
    runs = [_rollout(get_method("ppo-noise").make_env(STOMACH, {}, {}), actions)[0] for _ in range(2)]
    np.testing.assert_array_equal(runs[0], runs[1])
    np.testing.assert_array_equal(runs[0][:, : OBS_LAYOUT.dim], plain)
    noise = runs[0][:, OBS_LAYOUT.dim :]
    assert noise.shape[1] == 75 and abs(noise.std() - 1) < 0.15 and abs(noise.mean()) < 0.15
    assert not np.array_equal(noise[0], noise[1])


def test_oracle_learner_sees_the_plain_rollout_and_the_drift_free_jacobian():
    """``jedp-oracle``: the rewound probes leave the physics alone (its 15 entries are the plain env's step for
    step, in the moving Stomach-v1), and its J is the drift-corrected snapshot J at each state, which differs
    from the plain snapshot J there (the wall moves)."""
    actions = _random_actions(8, seed=5)
    plain, plain_r, _ = _rollout(gym.make(STOMACH_V1), actions)
    env = get_method("jedp-oracle").wrap(gym.make(STOMACH_V1), {})
    plain_snapshot = JacobianExploration(env.env, mode="snapshot")
    obs, _ = env.reset(seed=3)
    gaps = []
    for t, a in enumerate(actions):
        assert np.array_equal(obs[: OBS_LAYOUT.dim], plain[t])
        jac = obs[OBS_LAYOUT.dim :].reshape(5, OBS_LAYOUT.dim)
        np.testing.assert_array_equal(jac, env.last_jacobian)
        gaps.append(np.abs(jac - _jacobian_here(plain_snapshot, obs[: OBS_LAYOUT.dim])).max())
        obs, reward, terminated, truncated, _ = env.step(a)
        assert reward == plain_r[t]
        if terminated or truncated:
            break
    assert max(gaps) > 1e-3, "the reference probe must change J where the anatomy moves"


# ---------------------------------------------------------------- the methods
def test_ablation_methods_are_registered_outside_the_default_study():
    assert default_study_methods() == ("ppo", "jedp")
    for name in ABLATIONS:
        m = get_method(name)
        assert not m.in_default_study and m.summary
    colors = [m.color for m in METHODS.values()]
    assert len(set(colors)) == len(colors)
    flags = {get_method(n).observation_flags({"features": "all"}) for n in ("jedp", *ABLATIONS)}
    assert len(flags) == len(ABLATIONS) + 1, "fine-tuning across methods must be refused"


@pytest.mark.parametrize("name", ABLATIONS)
@pytest.mark.parametrize("features", ["all", "tip"])
def test_method_envs_match_their_observation_dim(name, features):
    m = get_method(name)
    settings = {"features": features}
    expected = {
        "jedp-drift": augmented_dim(features),
        "jedp-adaptive": augmented_dim(features),
        "jedp-oracle": augmented_dim(features),
        "jedp-loop": augmented_dim(features),
        "jedp-rr": OBS_LAYOUT.dim + 5,
        "jedp-residual": OBS_LAYOUT.dim + 5,
        "ppo-noise": augmented_dim("all"),
        "ppo-absolute": 18,
        "jedp-absolute": augmented_dim(features, ABSOLUTE_OBS_LAYOUT),
    }[name]
    assert m.observation_dim(settings) == expected
    for env in (m.wrap(gym.make(STOMACH), settings), m.make_env(STOMACH, {}, settings)):
        assert env.observation_space.shape == (expected,)
        obs, _ = env.reset(seed=0)
        assert obs.shape == (expected,)
        jac = next((e for e in _stack(env) if isinstance(e, JacobianExploration)), None)
        if name == "jedp-drift":
            assert jac.drift_correction and jac.exploration == "every_step"
        if name == "jedp-adaptive":
            assert jac.exploration == "adaptive" and jac.threshold_mm == DEFAULT_THRESHOLD_MM
        if name == "jedp-oracle":
            assert jac.mode == "snapshot" and jac.drift_correction and jac.exploration == "every_step"
        if name == "jedp-loop":
            assert (jac.mode, jac.probing, jac.delta, jac.drift_correction) == ("physical", "loop", 0.3, False)
        if name.endswith("absolute"):
            assert env.unwrapped.observation_mode == "absolute"
            assert env.spec.kwargs["observation"] == "absolute"  # what rebuilds it
        env.close()


@pytest.mark.parametrize(
    ("method", "env_kwargs", "match"),
    [("ppo", {"observation": "absolute"}, "ppo-absolute"), ("jedp-absolute", {"observation": "relative"}, "absolute")],
)
def test_a_contradictory_observation_is_refused_before_the_run_folder_exists(method, env_kwargs, match, tmp_path):
    from jedp.runs import TrainConfig
    from jedp.train import train

    cfg = TrainConfig(env_id=STOMACH, method=method, steps=64, env_kwargs=env_kwargs, out=str(tmp_path / "runs"))
    with pytest.raises(ValueError, match=match):
        train(cfg, progress_bar=False)
    assert not (tmp_path / "runs").exists() or not any((tmp_path / "runs").iterdir())


def test_method_env_arguments_are_checked():
    with pytest.raises(ValueError, match="ppo-absolute"):
        get_method("ppo").wrap(gym.make(STOMACH, observation="absolute"), {})
    with pytest.raises(ValueError, match="observation"):
        get_method("jedp-absolute").make_env(STOMACH, {"observation": "relative"}, {})
    with pytest.raises(ValueError, match="drift_correction"):
        get_method("jedp-drift").wrap(gym.make(STOMACH), {"drift_correction": False})
    oracle = get_method("jedp-oracle").wrap(gym.make(STOMACH), {"mode": "physical", "drift_correction": False})
    assert oracle.mode == "snapshot" and oracle.drift_correction  # the method's own, whatever the settings say
    env = get_method("jedp-adaptive").wrap(gym.make(STOMACH), {"threshold_mm": 2.0})
    assert env.threshold_mm == 2.0


@pytest.fixture(scope="module")
def hyperparams(tmp_path_factory) -> Path:
    """ppo.yml with 256-step rollouts (else 1024 steps would hold no update); every other value is the paper's."""
    from jedp.train.hyperparams import DEFAULT_HYPERPARAMS

    table = yaml.safe_load(DEFAULT_HYPERPARAMS.read_text())
    table[STOMACH].update(n_steps=256)
    path = tmp_path_factory.mktemp("hp") / "ppo_short.yml"
    path.write_text(yaml.safe_dump(table))
    return path


@pytest.mark.parametrize("name", ABLATIONS)
def test_each_ablation_trains_and_evaluates(name, hyperparams, tmp_path):
    from jedp.evaluate.evaluate import make_eval_env
    from jedp.runs import TrainConfig, load_model
    from jedp.train import train

    cfg = TrainConfig(method=name, steps=1024, n_envs=1, out=str(tmp_path), seed=1, hyperparams=str(hyperparams))
    run = train(cfg, progress_bar=False, argv=["jedp", "train", "--method", name])
    model = load_model(run)
    dim = get_method(name).observation_dim(cfg.jacobian)
    assert model.observation_space.shape == (dim,)
    if name == "jedp-oracle":  # the run records the mode it really used, not the generic default
        from jedp.runs import load_run_config

        assert load_run_config(run).jacobian["mode"] == "snapshot"
    assert model.num_timesteps >= 1024
    env, _ = make_eval_env(run)  # evaluation builds the method's env too (absolute ones included)
    obs, _ = env.reset(seed=0)
    action, _ = model.predict(obs, deterministic=True)
    env.step(action)
    assert obs.shape == (dim,)
    env.close()


def test_evaluation_records_the_share_of_decisions_that_probed():
    from jedp.evaluate.metrics import summarize
    from jedp.evaluate.rollout import run_episode

    def hold(obs):
        return np.zeros(5, np.float32)

    shares = {}
    for name, env in {
        "plain": gym.make(STOMACH),
        "every_step": JacobianExploration(gym.make(STOMACH)),
        "adaptive_huge": JacobianExploration(gym.make(STOMACH), exploration="adaptive", threshold_mm=1e6),
    }.items():
        ep, _, _ = run_episode(env, hold, target_index=0, seed=0)
        shares[name] = ep.probe_share
        assert np.isclose(summarize([ep])["probe_share"], ep.probe_share, equal_nan=True)
    assert np.isnan(shares["plain"])
    assert shares["every_step"] == 1.0
    assert 0 < shares["adaptive_huge"] < 0.05  # the probe at reset only
