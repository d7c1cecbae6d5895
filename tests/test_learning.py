"""Long learning check (marked slow, not in CI): both methods clearly beat a random policy."""

from __future__ import annotations

import gymnasium as gym
import pytest

import jedp  # noqa: F401
from jedp.controllers import make_controller
from jedp.evaluate.evaluate import evaluate_run
from jedp.evaluate.metrics import summarize
from jedp.evaluate.rollout import run_sequence
from jedp.train import TrainConfig, train


@pytest.mark.slow
@pytest.mark.parametrize("method", ["ppo", "jedp"])
def test_policy_beats_random_on_targetlist_a(method, tmp_path):
    run = train(TrainConfig(method=method, steps=40_000, out=str(tmp_path)), progress_bar=False)
    trained = evaluate_run(run, target_list="A", total_steps=2000, progress=False)["overall"]["SR"]
    env = gym.make("JEDP/Stomach-v0", target_list="A")
    rnd = summarize(run_sequence(env, make_controller("random", env), total_steps=2000).episodes)["SR"]
    assert trained >= rnd + 30.0, (trained, rnd)
