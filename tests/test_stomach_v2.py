"""JEDP/Stomach-v2: the paper's 4 Hz decisions with the probes inside them, and episodes that start in the body."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import jedp  # noqa: F401  (registers the envs)
from jedp.anatomies.stomach_v2 import DECISION_S, ENV_KWARGS_V2, PROBE_S, START_V2, TARGET_REACH_MM
from jedp.jacobian import JacobianExploration
from jedp.sim.start_states import StartStates, start_states

ENV = "JEDP/Stomach-v2"


@pytest.fixture(scope="module")
def env():
    e = gym.make(ENV, target_list="B")
    yield e
    e.close()


def test_decision_is_the_papers_250_ms_and_frames_follow_it(env):
    base = env.unwrapped
    assert base.dt == DECISION_S == 0.25
    assert base.metadata["render_fps"] == 4
    assert gym.make("JEDP/Stomach-v1").unwrapped.metadata["render_fps"] == 17  # v1: one frame per 60 ms
    env.reset(seed=0)
    t0 = base.physics.data.time
    for _ in range(3):
        _, _, _, _, info = env.step(np.zeros(5, np.float32))
        assert info["decision_s"] == pytest.approx(0.25, abs=1e-9)
    assert base.physics.data.time - t0 == pytest.approx(0.75, abs=1e-9)
    assert info["episode_time_s"] == pytest.approx(0.75, abs=1e-9)


@pytest.mark.parametrize("probing", ["sequential", "loop"])
def test_jedp_probes_lie_inside_the_decision(probing):
    """A JEDP-RL decision lasts 250 ms like PPO-RL's: six probe periods of 25 ms, then the action for 100 ms."""
    env = JacobianExploration(gym.make(ENV), probing=probing)
    base = env.unwrapped
    env.reset(seed=1)
    t_decision = base.physics.data.time  # after the reset's probes
    assert t_decision - base._episode_start_s == pytest.approx(6 * PROBE_S, abs=1e-9)
    for _ in range(3):
        _, _, _, _, info = env.step(np.full(5, 0.1, np.float32))
        assert info["decision_s"] == pytest.approx(DECISION_S, abs=1e-9)
        # the next decision's probes have run again: 150 ms into it
        assert base.physics.data.time - base._decision_time_s == pytest.approx(6 * PROBE_S, abs=1e-9)
    env.close()


def test_snapshot_probes_rewind_so_the_action_gets_the_whole_decision():
    env = JacobianExploration(gym.make(ENV), mode="snapshot")
    env.reset(seed=2)
    _, _, _, _, info = env.step(np.zeros(5, np.float32))
    assert info["decision_s"] == pytest.approx(DECISION_S, abs=1e-9)
    env.close()


def test_episodes_start_inside_the_body_at_stored_poses(env):
    base = env.unwrapped
    seen = set()
    for seed in range(12):
        _, info = env.reset(seed=seed)
        seen.add(info["start_index"])
        lo, hi = START_V2.depth_mm
        assert lo - 1e-6 <= base.physics.insertion_mm <= hi + 1e-6
        # the tip is past the cardia, in the stomach body (v1's straight start has it 4 mm past the cardia)
        assert np.linalg.norm(info["tip_mm"]) > 20.0
        assert info["path_length_mm"] == 0.0 and info["episode_time_s"] == 0.0
    assert len(seen) > 3  # starts are drawn, not fixed
    # the stored set is scripted once per process and shared
    assert base._start_states is start_states(base.physics, START_V2)


def test_same_seed_same_episode():
    runs = []
    for _ in range(2):
        e = JacobianExploration(gym.make(ENV))
        obs, _ = e.reset(seed=7)
        out = [obs]
        for _ in range(4):
            obs, r, *_ = e.step(np.array([0.2, 0.0, -0.1, 0.0, 0.3], np.float32))
            out.append(np.append(obs, r))
        runs.append(np.concatenate(out))
        e.close()
    np.testing.assert_array_equal(runs[0], runs[1])


def test_the_scripted_start_reaches_its_pose():
    """A start state is where its script commanded: the drive and cables arrived and the tip followed the pull."""
    cfg = StartStates(count=2, depth_mm=(70.0, 70.0), bend_pull_mm=(1.5, 1.5), seed=3)
    base = gym.make(ENV).unwrapped
    states = start_states(base.physics, cfg)
    for s in states:
        assert s.actuation_mm[4] == pytest.approx(70.0)
        assert s.actuation_mm[:4].sum() == pytest.approx(1.5)
        base.physics.restore_state(s.physics)
        np.testing.assert_allclose(base.physics.setpoint_mm, s.actuation_mm, atol=1e-9)  # the servos arrived
    assert not np.allclose(states[0].tip_mm, states[1].tip_mm)  # two bend directions, two tips


def test_targets_lie_in_the_calibrated_reach_of_the_starts(env):
    """Each target was generated 100-130 mm from one start's tip; from the other starts it lies near that band."""
    base = env.unwrapped
    starts = start_states(base.physics, START_V2)
    tips = np.array([s.tip_mm for s in starts])
    lo, hi = TARGET_REACH_MM
    for t in base.target_positions_mm:
        d = np.linalg.norm(tips - t, axis=1)
        assert lo - 25.0 < np.median(d) < hi + 25.0


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"count": 0}, "count"),
        ({"depth_mm": (80.0, 60.0)}, "depth_mm"),
        ({"bend_pull_mm": (-1.0, 1.0)}, "bend_pull_mm"),
        ({"settle_s": float("nan")}, "settle_s"),
    ],
)
def test_bad_start_ranges_get_a_clear_error(kwargs, match):
    with pytest.raises(ValueError, match=match):
        StartStates(**kwargs)


def test_bad_env_options_get_a_clear_error():
    with pytest.raises(ValueError, match="start"):
        gym.make(ENV, start=(60, 90))
    with pytest.raises(ValueError, match="probes_in_decision"):
        gym.make(ENV, probes_in_decision="yes")


def test_gains_keep_v1s_speeds():
    # 250 / 60 of v1's 5 mm and 1 mm per unit: the same mm/s at the action limit.
    assert ENV_KWARGS_V2["insertion_gain_mm"] * 0.4 / DECISION_S == pytest.approx(5.0 * 0.4 / 0.06)
    assert ENV_KWARGS_V2["tendon_gain_mm"] * 0.4 / DECISION_S == pytest.approx(1.0 * 0.4 / 0.06)


@pytest.mark.parametrize("wrapped", [False, True])
def test_check_env(wrapped):
    e = gym.make(ENV).unwrapped
    if wrapped:
        e = JacobianExploration(e)
    check_env(e, skip_render_check=True)
    e.close()


def test_evaluations_report_navigation_time_in_simulated_seconds():
    from jedp.evaluate.metrics import Episode, summarize
    from jedp.evaluate.rollout import run_episode

    e = gym.make(ENV, max_episode_steps=3)
    ep, steps, _ = run_episode(e, lambda obs: np.zeros(5, np.float32), target_index=0, seed=0)
    e.close()
    assert steps == 3 and ep.time_s == pytest.approx(3 * DECISION_S)
    m = summarize([Episode(0, True, 1.0, 4, 10.0, time_s=1.0), Episode(1, False, 9.0, 72, 50.0, time_s=18.0)])
    assert m["NT"] == 1.0 and m["NT_all"] == pytest.approx(9.5)  # NT over successes, like NS


def test_a_restored_snapshot_restores_the_decision_clock():
    """After a restore, the next step's action gets what the restored decision had left, not what the
    discarded timeline had."""
    env = JacobianExploration(gym.make(ENV))
    base = env.unwrapped
    env.reset(seed=3)  # the probes ran: 150 ms of the first decision are spent
    snap = base.save_state()
    _, _, _, _, info = env.step(np.zeros(5, np.float32))  # and the next decision's probes too
    base.restore_state(snap)
    t0 = base.physics.data.time
    _, _, _, _, info = base.step(np.zeros(5, np.float32))
    assert base.physics.data.time - t0 == pytest.approx(DECISION_S - 6 * PROBE_S, abs=1e-9)
    assert info["decision_s"] == pytest.approx(DECISION_S, abs=1e-9)
    env.close()


def test_the_dense_jacobian_is_the_same_simulation_up_to_rounding():
    """v2 steps on a dense constraint Jacobian (cheaper here): the sparse one gives the same motion, summed in
    another order, so the two agree to far below a micrometre over a decision in contact."""
    import dataclasses

    import mujoco

    from jedp.anatomies.registry import anatomy_of_env
    from jedp.sim import SimConfig

    sim = anatomy_of_env(ENV).sim_config()
    assert sim.jacobian == "dense" and sim.solver == "newton" and not sim.wall_pairs
    envs = [gym.make(ENV, sim=dataclasses.replace(sim, jacobian=j)).unwrapped for j in ("dense", "sparse")]
    jac = mujoco.mjtJacobian
    assert [e.physics.model.opt.jacobian for e in envs] == [jac.mjJAC_DENSE, jac.mjJAC_SPARSE]
    tips = []
    for e in envs:
        e.reset(seed=1)
        a = np.array([0.4, 0.0, 0.0, 0.0, 0.4], np.float32)  # bend into the body's wall while inserting
        obs = [e.step(a)[0] for _ in range(3)]
        assert obs[-1][14] > 0.5, "not in contact: the test checks nothing"
        tips.append(np.array([o[:3] for o in obs]))
    assert np.abs(tips[0] - tips[1]).max() < 1e-3  # mm
    with pytest.raises(ValueError, match=r"SimConfig\.jacobian must be one of"):
        SimConfig(jacobian="banded")
