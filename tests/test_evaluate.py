"""Metrics on hand-made trajectories and the evaluation sequence."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import jedp  # noqa: F401
from jedp.controllers import make_controller
from jedp.evaluate.metrics import Episode, path_length, per_branch, per_target, summarize
from jedp.evaluate.rollout import run_sequence


def test_straight_path_has_its_length():
    pts = np.stack([np.linspace(0, 10, 11), np.zeros(11), np.zeros(11)], axis=1)
    assert path_length(pts) == pytest.approx(10.0)
    square = np.array([[0, 0, 0], [3, 0, 0], [3, 4, 0], [0, 4, 0], [0, 0, 0]], float)
    assert path_length(square) == pytest.approx(14.0)
    assert path_length(np.zeros((1, 3))) == 0.0


def test_summary_metrics_exact():
    eps = [
        Episode(0, True, 2.0, 20, 10.0, 1.0),
        Episode(1, True, 1.0, 30, 20.0, 3.0),
        Episode(0, False, 9.0, 100, 50.0, 5.0),
        Episode(1, False, 12.0, 100, 70.0, 7.0),
    ]
    m = summarize(eps)
    assert m["SR"] == pytest.approx(50.0)
    assert m["AE"] == pytest.approx((2 + 1 + 9 + 12) / 4)
    assert m["NS"] == pytest.approx(25.0)  # successful episodes only
    assert m["TL"] == pytest.approx(15.0)
    assert m["TL_probe"] == pytest.approx(2.0)
    assert m["NS_all"] == pytest.approx(62.5)
    pt = per_target(eps)
    assert pt[0]["SR"] == 50.0 and pt[0]["AE"] == pytest.approx(5.5)


def test_per_branch_success():
    eps = [Episode(0, True, 1, 10, 1, branch="upper")] * 9 + [Episode(0, False, 5, 10, 1, branch="upper")]
    eps += [Episode(1, True, 1, 10, 1, branch="lower")] + [Episode(1, False, 5, 10, 1, branch="lower")] * 9
    pb = per_branch(eps, ("upper", "lower"))
    assert pb["upper"]["SR"] == pytest.approx(90.0)
    assert pb["lower"]["SR"] == pytest.approx(10.0)
    assert pb["ratio"]["upper_to_lower_SR"] == pytest.approx(9.0)


class _CountingEnv(gym.Env):
    """Episodes of a fixed length; the cheapest env that respects the interface run_sequence needs."""

    observation_space = gym.spaces.Box(-1, 1, (15,), np.float32)
    action_space = gym.spaces.Box(-0.4, 0.4, (5,), np.float32)

    def __init__(self, length: int = 37) -> None:
        self.length = length
        self.target_positions_mm = np.zeros((10, 3))
        self.t = 0
        self.k = 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        self.k = options["target_index"]
        return np.zeros(15, np.float32), {}

    def step(self, action):
        self.t += 1
        done = self.t >= self.length
        info = {
            "target_index": self.k,
            "is_success": self.k % 2 == 0,
            "distance_mm": 1.0,
            "path_length_mm": 2.0,
            "branch": None,
        }
        return np.zeros(15, np.float32), 0.0, done, False, info


def test_sequence_runs_exactly_the_step_budget_and_cycles_targets():
    env = _CountingEnv(37)
    res = run_sequence(env, lambda o: np.zeros(5, np.float32), total_steps=10_000)
    assert res.steps_run == 10_000
    assert len(res.episodes) == 10_000 // 37
    assert res.incomplete_steps == 10_000 % 37
    assert [e.target_index for e in res.episodes[:12]] == [*range(10), 0, 1]
    assert summarize(res.episodes)["SR"] == pytest.approx(
        100 * np.mean([e.target_index % 2 == 0 for e in res.episodes])
    )


def test_deterministic_evaluation_repeats():
    def run():
        env = gym.make("JEDP/Stomach-v0", target_list="B")
        res = run_sequence(env, make_controller("jacobian", env), total_steps=150, seed=4)
        return [(e.target_index, e.steps, e.final_error_mm, e.path_mm) for e in res.episodes], res.steps_run

    a, b = run(), run()
    assert a == b
    assert a[1] == 150


# ---------------------------------------------------------------- TL per decision and distinct episodes
def test_summary_of_decision_path_and_distinct_episodes_exact():
    tip_a, tip_b = (60.0, 1.0, 2.0), (60.0, 1.0, 2.5)
    eps = [
        Episode(0, True, 2.0, 20, 10.0, 1.0, path_per_decision_mm=8.0, final_tip_mm=tip_a),
        Episode(0, True, 2.0, 20, 10.0, 1.0, path_per_decision_mm=8.0, final_tip_mm=(60.001, 1.002, 1.9999)),
        Episode(0, False, 9.0, 100, 50.0, 5.0, path_per_decision_mm=30.0, final_tip_mm=tip_b),
        Episode(1, True, 1.0, 30, 20.0, 3.0, path_per_decision_mm=12.0, final_tip_mm=tip_a),
    ]
    m = summarize(eps)
    assert m["TL"] == pytest.approx(40.0 / 3)  # unchanged: substep-summed, successful episodes
    assert m["TL_decision"] == pytest.approx(28.0 / 3)
    assert m["TL_decision_all"] == pytest.approx(58.0 / 4)
    # Same target and final tip to 0.01 mm: one trajectory; another target is another trajectory.
    assert m["distinct_episodes"] == 3
    pt = per_target(eps)
    assert pt[0]["distinct_episodes"] == 2 and pt[1]["distinct_episodes"] == 1
    # Without a recorded tip nothing tells episodes apart, and nothing is made up.
    assert summarize([Episode(0, True, 1, 10, 1)] * 3)["distinct_episodes"] == 1
    assert np.isnan(summarize([Episode(0, True, 1, 10, 1)])["TL_decision"])


def _proportional(obs: np.ndarray) -> np.ndarray:
    """A deterministic policy steering on the target-relative tip position (no probes: cheap)."""
    err = -obs[:3]
    a = np.zeros(5, np.float32)
    a[4] = 0.05 * err[0]
    a[0], a[2] = 0.1 * max(err[1], 0.0), 0.1 * max(-err[1], 0.0)
    a[1], a[3] = 0.1 * max(err[2], 0.0), 0.1 * max(-err[2], 0.0)
    return np.clip(a, -0.4, 0.4)


def _press(obs: np.ndarray) -> np.ndarray:
    """Bend towards +z and insert: the robot ends up on the (moving) wall."""
    return np.array([0, 0.4, 0, 0, 0.4], np.float32)


@pytest.mark.parametrize("policy", [_proportional, _press])
def test_deterministic_repeats_in_a_motionless_stomach_count_once(policy):
    env = gym.make("JEDP/Stomach-v0", target_list="B", peristalsis_scale=0.0)
    res = run_sequence(env, policy, total_steps=600, seed=0, n_targets=2)
    assert len(res.episodes) >= 6  # every target repeated at least 3 times
    assert all(e.final_tip_mm is not None and len(e.final_tip_mm) == 3 for e in res.episodes)
    assert summarize(res.episodes)["distinct_episodes"] == 2
    assert {k: m["distinct_episodes"] for k, m in per_target(res.episodes).items()} == {0: 1, 1: 1}


def test_random_phase_gives_distinct_episodes_on_the_moving_wall():
    env = gym.make("JEDP/Stomach-v0", target_list="B")  # default peristalsis, a random phase every episode
    res = run_sequence(env, _press, total_steps=600, seed=0, n_targets=2)
    pt = per_target(res.episodes)
    assert all(m["distinct_episodes"] > 1 for m in pt.values())
    assert summarize(res.episodes)["distinct_episodes"] > 2


def test_episode_records_the_decision_path_and_final_tip():
    env = gym.make("JEDP/Stomach-v0", target_list="B", peristalsis_scale=0.0)
    res = run_sequence(env, _proportional, total_steps=200, seed=0, n_targets=2)
    ep = res.episodes[0]
    assert 0 < ep.path_per_decision_mm <= ep.path_mm + 1e-9
    assert ep.success
    d = ep.to_dict()
    assert len(d["final_tip_mm"]) == 3
    target = env.unwrapped.target_positions_mm[ep.target_index]
    assert np.linalg.norm(np.array(ep.final_tip_mm) - target) == pytest.approx(ep.final_error_mm, abs=1e-9)


def test_evaluation_json_reports_distinct_episodes_and_decision_tl(tmp_path, capsys):
    import json

    from jedp.evaluate.evaluate import evaluate_controller, print_report

    out = tmp_path / "eval.json"
    result = evaluate_controller(
        "random", env_id="JEDP/Stomach-v0", total_steps=120, peristalsis_scale=0.0, out=out, progress=False
    )
    saved = json.loads(out.read_text())
    assert saved["distinct_tip_resolution_mm"] == 0.01
    for m in (saved["overall"], *saved["per_target"].values()):
        assert {"distinct_episodes", "TL_decision", "TL_decision_all", "TL"} <= set(m)
    assert saved["overall"]["distinct_episodes"] == len(saved["episodes"])  # random actions: all different
    assert all(len(e["final_tip_mm"]) == 3 and "path_per_decision_mm" in e for e in saved["episodes"])
    print_report(result)
    printed = capsys.readouterr().out
    assert "distinct" in printed and "TL/dec" in printed
