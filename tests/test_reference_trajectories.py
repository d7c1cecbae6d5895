"""v0 and v1 keep their physics: reference trajectories bit for bit on the machine they were made on, and
within 0.1 um over their first steps on any other (``jedp.evaluate.reference``)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from jedp.evaluate.reference import CASES, CROSS_HOST_STEPS, CROSS_HOST_TOL_MM, case_key, reference_trajectory
from jedp.runs.machine import machine_info, numerics_key

REFERENCES = json.loads((Path(__file__).parent / "data" / "reference_trajectories.json").read_text())


def _bit_exact_reference() -> dict | None:
    here = numerics_key(machine_info())
    return next((m for m in REFERENCES["machines"] if m["numerics"] == here), None)


@pytest.fixture(scope="module", params=CASES, ids=[case_key(*c) for c in CASES])
def trajectory(request):
    return case_key(*request.param), reference_trajectory(*request.param)


def test_tip_path_starts_as_the_reference_on_any_machine(trajectory):
    key, traj = trajectory
    ours, ref = np.array(traj["tip_mm"]), np.array(REFERENCES["tip_mm"][key])
    assert ours.shape == ref.shape
    first = slice(0, CROSS_HOST_STEPS)
    assert np.abs(ours[first] - ref[first]).max() < CROSS_HOST_TOL_MM, f"{key}: the tip path moved (physics changed?)"
    assert np.ptp(ref[first], axis=0).max() > 0.5  # the reference actions really move the tip in those steps


def test_trajectory_is_bit_identical_on_the_reference_machine(trajectory):
    key, traj = trajectory
    ref = _bit_exact_reference()
    if ref is None:
        pytest.skip(
            "no bit-exact reference for this CPU and these versions "
            "(make one with scripts/make_reference_trajectories.py on a known-good commit)"
        )
    assert traj["sha256"] == ref["sha256"][key], (
        f"{key}: the physics differs from the reference made on {ref['machine']}"
    )
    assert traj["sha256_seen"] == ref["sha256_seen"][key], f"{key}: observations, rewards or infos differ"
