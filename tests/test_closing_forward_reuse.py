"""Two exact savings on the forward passes between control periods, each the same trajectory bit for bit:

* a period starts with ``mj_step2`` where the previous closing forward ran at the same state
  (``EndoscopePhysics.reuse_closing_forward``), and with a full ``mj_step`` wherever the state or the option
  flags changed in between;
* a contact-free period's closing forward leaves the acceleration stage out
  (``EndoscopePhysics.lazy_closing_acceleration``): its one reading, the contact sensor, is zero then.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import jedp  # noqa: F401  (registers the env ids)
from jedp.evaluate.reference import reference_trajectory
from jedp.sim import EndoscopePhysics
from jedp.sim.physics import _all_finite, _within_bounds


@pytest.fixture
def step2_calls(monkeypatch) -> list[int]:
    calls = [0]
    original = mujoco.mj_step2

    def counted(m, d):
        calls[0] += 1
        original(m, d)

    monkeypatch.setattr(mujoco, "mj_step2", counted)
    return calls


@pytest.mark.parametrize(
    "env_id, probing",
    [("JEDP/Stomach-v0", False), ("JEDP/Vessel-v0", False), ("JEDP/Stomach-v1", True), ("JEDP/Vessel-v2", False)],
)
def test_the_savings_keep_every_bit(env_id, probing, monkeypatch, step2_calls):
    """40 random steps (JEDP-RL's probes between them where ``probing``): every step's time, qpos, qvel and
    everything the learner sees agree bit for bit with each saving on and off, and the savings really ran."""
    monkeypatch.setattr(EndoscopePhysics, "reuse_closing_forward", False)
    monkeypatch.setattr(EndoscopePhysics, "lazy_closing_acceleration", False)
    full = reference_trajectory(env_id, probing)
    assert step2_calls[0] == 0
    for reuse, lazy in ((True, False), (False, True), (True, True)):
        monkeypatch.setattr(EndoscopePhysics, "reuse_closing_forward", reuse)
        monkeypatch.setattr(EndoscopePhysics, "lazy_closing_acceleration", lazy)
        step2_calls[0] = 0
        saved = reference_trajectory(env_id, probing)
        if reuse:
            assert step2_calls[0] >= 40, "the periods did not start with mj_step2"
        assert saved["sha256"] == full["sha256"], f"{env_id}, reuse {reuse}, lazy {lazy}: the physics differs"
        assert saved["sha256_seen"] == full["sha256_seen"], f"{env_id}, reuse {reuse}, lazy {lazy}: what is seen"


@pytest.mark.parametrize("env_id", ["JEDP/Stomach-v0", "JEDP/Vessel-v0", "JEDP/Stomach-v1"])
def test_a_lazy_close_reads_what_mj_forward_reads(env_id):
    """At every period's end, with and without contacts, the sensors, kinematics and contacts after the lazy
    close equal ``mj_forward``'s at the same state; ``forward()`` completes the acceleration stage."""
    env = gym.make(env_id).unwrapped
    env.reset(seed=1)
    phys = env.physics
    m = phys.model
    scratch = mujoco.MjData(m)
    full = mujoco.mjtState.mjSTATE_INTEGRATION
    state = np.empty(mujoco.mj_stateSize(m, full))
    rng = np.random.default_rng(1)
    free = touching = 0
    for _ in range(60):
        a = rng.uniform(-1.0, 1.0, 5)
        a[4] = abs(a[4])  # keep inserting: the tip travels and meets the wall
        env.step(a.astype(np.float32))
        d = phys.data
        mujoco.mj_getState(m, d, state, full)
        mujoco.mj_setState(m, scratch, state, full)
        scratch.ctrl[:], scratch.qfrc_applied[:], scratch.xfrc_applied[:] = d.ctrl, d.qfrc_applied, d.xfrc_applied
        mujoco.mj_forward(m, scratch)
        np.testing.assert_array_equal(d.sensordata, scratch.sensordata)
        np.testing.assert_array_equal(d.xpos, scratch.xpos)
        assert d.ncon == scratch.ncon
        free += d.ncon == 0
        touching += d.ncon > 0
    assert free and (touching or env_id == "JEDP/Stomach-v0"), (free, touching)
    phys.forward()
    np.testing.assert_array_equal(phys.data.qacc, scratch.qacc)


def test_a_changed_state_or_flag_gets_a_full_step(step2_calls):
    env = gym.make("JEDP/Stomach-v0").unwrapped
    env.reset(seed=0)
    phys = env.physics
    for _ in range(3):
        env.step(np.full(5, 0.3, np.float32))
    before = step2_calls[0]
    assert phys.step()
    assert step2_calls[0] == before + 1, "an untouched state reuses the closing forward"

    phys.data.qvel[7] += 1e-3  # a caller wrote the state: the forward pass's results are stale
    snapshot = phys.save_state()
    assert phys.step()
    assert step2_calls[0] == before + 1
    moved = phys.data.qpos.copy()
    # The same start through a full mj_step gives the same result (restore_state ends with mj_forward).
    phys.restore_state(snapshot)
    assert phys.step()
    np.testing.assert_array_equal(phys.data.qpos, moved)

    with phys.contacts_disabled():  # the probes' flags: the closing forward ran with contacts on
        used = step2_calls[0]
        assert phys.step()
        assert step2_calls[0] == used
        assert phys.step()  # within the same flags it reuses again
        assert step2_calls[0] == used + 1


def test_bounds_and_finiteness_checks_match_the_elementwise_rules():
    """``_within_bounds`` is MuJoCo's ``!mju_isBad`` for every entry, ``_all_finite`` numpy's ``isfinite``,
    including where the square-sum shortcut cannot decide (NaN, inf, overflow, entries at the bound)."""
    rng = np.random.default_rng(0)
    specials = [np.nan, np.inf, -np.inf, mujoco.mjMAXVAL, -mujoco.mjMAXVAL, 1.0000001e10, 1e154, 1e200, 0.0]
    for _ in range(400):
        x = rng.normal(0.0, 10.0 ** rng.uniform(-3, 12), rng.integers(1, 40))
        for i in rng.integers(0, len(x), rng.integers(0, 3)):
            x[i] = specials[rng.integers(len(specials))]
        y = rng.normal(size=5)
        expected_bounds = bool(np.all(np.abs(x) <= mujoco.mjMAXVAL))  # NaN compares False
        assert _within_bounds(x) == expected_bounds, x
        assert _all_finite(x, y) == bool(np.isfinite(x).all()), x
        assert _all_finite(y, x) == bool(np.isfinite(x).all()), x
    assert _within_bounds(np.full(400, 9e9))  # each entry in bounds, their square sum far above the bound


def test_env_bound_benchmark_runs_and_checks_its_variants_agree(tmp_path):
    """``benchmarks/env_bound.py`` on one short episode: the table, with every variant's observations equal."""
    root = Path(__file__).resolve().parents[1]
    out = tmp_path / "env_bound.md"
    args = ["--envs", "JEDP/Stomach-v0", "--episodes", "1", "--repeats", "1", "--max-steps", "20", "--out", str(out)]
    res = subprocess.run(
        [sys.executable, str(root / "benchmarks" / "env_bound.py"), *args],
        cwd=root,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert res.returncode == 0, res.stderr[-3000:]
    row = next(line for line in out.read_text().splitlines() if line.startswith("| JEDP/Stomach-v0 |"))
    assert row.endswith("| yes |"), row
    assert "| 1 x 1 | 20 | 12 |" in row
