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
