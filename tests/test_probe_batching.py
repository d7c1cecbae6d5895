"""Batched probes: a physical-mode probing run as one rollout equals probing one move at a time, bit for bit."""

from __future__ import annotations

import contextlib

import gymnasium as gym
import numpy as np
import pytest

import jedp  # noqa: F401  (registers the env ids)
from jedp.envs.endoscope_env import EndoscopeEnv
from jedp.jacobian import JacobianExploration
from jedp.sim import EndoscopePhysics


def _actions(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    acts = rng.uniform(-0.3, 0.3, (n, 5)).astype(np.float32)
    acts[:, 4] = np.abs(acts[:, 4])  # keep inserting: the tip travels (and in v1 meets the wall)
    return acts


def _run(env_id: str, batch: bool, monkeypatch, steps: int, **wrapper_kwargs):
    monkeypatch.setattr(EndoscopeEnv, "batch_probes", batch)
    env = JacobianExploration(gym.make(env_id), **wrapper_kwargs)
    obs, info = env.reset(seed=5)
    out = [(obs, 0.0, info)]
    for a in _actions(steps):
        obs, reward, terminated, truncated, info = env.step(a)
        out.append((obs, reward, info))
        if terminated or truncated:
            break
    base = env.unwrapped
    return out, base.save_state()[0].mj_state, base.physics.tip_path_mm, base.probe_path_mm


def _count_batches(monkeypatch) -> list[int]:
    calls: list[int] = []
    original = EndoscopePhysics.step_increments

    def counted(self, increments, n_substeps):
        calls.append(len(increments))
        return original(self, increments, n_substeps)

    monkeypatch.setattr(EndoscopePhysics, "step_increments", counted)
    return calls


def _assert_same(a, b) -> None:
    (steps_a, state_a, path_a, probe_a), (steps_b, state_b, path_b, probe_b) = a, b
    assert len(steps_a) == len(steps_b)
    for (oa, ra, ia), (ob, rb, ib) in zip(steps_a, steps_b, strict=True):
        np.testing.assert_array_equal(oa, ob)
        assert ra == rb
        assert ia.keys() == ib.keys()
        for k in ia:
            np.testing.assert_array_equal(ia[k], ib[k], err_msg=k)
    np.testing.assert_array_equal(state_a, state_b)
    assert (path_a, probe_a) == (path_b, probe_b)


@pytest.mark.parametrize(
    ("env_id", "kwargs"),
    [
        ("JEDP/Stomach-v0", {}),
        ("JEDP/Stomach-v0", {"drift_correction": True, "features": "tip"}),
        ("JEDP/Stomach-v1", {}),  # its target rides on a moving wall patch
    ],
)
def test_batched_probes_equal_one_by_one(env_id, kwargs, monkeypatch):
    one_by_one = _run(env_id, False, monkeypatch, 25, **kwargs)
    calls = _count_batches(monkeypatch)
    batched = _run(env_id, True, monkeypatch, 25, **kwargs)
    # The batched path did run (collision-free probings), each with every probe and the return move.
    assert calls and set(calls) == {7 if kwargs.get("drift_correction") else 6}
    _assert_same(one_by_one, batched)


def test_unstable_batch_falls_back_to_one_by_one(monkeypatch):
    """A batch that reports instability is undone and probed move by move: the run is the unbatched one."""
    one_by_one = _run("JEDP/Stomach-v0", False, monkeypatch, 10)
    original = EndoscopePhysics.step_increments
    calls: list[int] = []

    def unstable(self, increments, n_substeps):
        calls.append(1)
        original(self, increments, n_substeps)  # run it (the state moves on), then report a failure
        return None

    monkeypatch.setattr(EndoscopePhysics, "step_increments", unstable)
    _assert_same(one_by_one, _run("JEDP/Stomach-v0", True, monkeypatch, 10))
    assert len(calls) == 11  # the reset's probing and one per step


@pytest.mark.parametrize("contacts", [False, True])
def test_step_increments_equals_set_actuation_and_step(contacts):
    """The physics call itself: states, path and command equal period-by-period stepping (with contacts
    on too, where only the intermediate ends' contact readings would differ)."""
    increments = np.array([[0.5, 0, 0, 0, 1.0], [0, 0.5, 0, 0, 0], [0, 0, 0.4, 0, 0.3], [-0.5, -0.5, -0.4, 0, -1.3]])
    runs = []
    for batched in (False, True):
        env = gym.make("JEDP/Stomach-v1").unwrapped
        env.reset(seed=2)
        phys = env.physics
        for _ in range(8):  # press into the wall first
            env.step(np.array([0.4, 0.0, 0.0, 0.0, 1.0]))
        with contextlib.nullcontext() if contacts else phys.contacts_disabled():
            if batched:
                ends = phys.step_increments(increments, 4)
                assert ends is not None
                tips = [e.tip_pos_mm for e in ends]
            else:
                tips = []
                for inc in increments:
                    phys.set_actuation(phys.pulls_mm + inc[:4], phys.insertion_mm + inc[4])
                    assert phys.step(4)
                    tips.append(phys.tip_pos_mm.copy())
        runs.append((np.array(tips), phys.save_state(), phys.actuation_mm, phys.data.sensordata.copy()))
    (tips_a, state_a, cmd_a, sens_a), (tips_b, state_b, cmd_b, sens_b) = runs
    np.testing.assert_array_equal(tips_a, tips_b)
    np.testing.assert_array_equal(state_a.mj_state, state_b.mj_state)
    assert state_a.tip_path_mm == state_b.tip_path_mm
    np.testing.assert_array_equal(cmd_a, cmd_b)
    np.testing.assert_array_equal(sens_a, sens_b)


def test_step_increments_refuses_link_forces():
    env = gym.make("JEDP/Vessel-v1").unwrapped
    env.reset(seed=0)
    with pytest.raises(ValueError, match="flow"):
        env.physics.step_increments(np.zeros((2, 5)), 4)
