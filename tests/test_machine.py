"""Where a result was made: the machine record, its one-line form, and the tally a report and status show."""

from __future__ import annotations

import json

import mujoco
import numpy as np

from jedp.runs.machine import NUMERICS_KEYS, machine_info, machine_line, numerics_differ, tally_machines, tally_text


def test_machine_info_names_the_cpu_cores_and_the_libraries_that_decide_the_last_bits():
    info = machine_info()
    assert set(NUMERICS_KEYS) <= set(info) and info["cores"] >= 1 and info["usable_cores"] >= 1
    assert info["mujoco"] == mujoco.__version__ and info["numpy"] == np.__version__
    assert info["cpu"] and info["cpu"] != "unknown" and info["cpu_features"]
    json.dumps(info)  # JSON-ready
    line = machine_line(info)
    assert info["cpu"] in line and f"MuJoCo {mujoco.__version__}" in line and "torch" in line
    assert "not recorded" in machine_line(None)


def test_numerics_differ_names_what_breaks_bit_identity():
    a = machine_info()
    assert numerics_differ(a, dict(a)) == []
    assert numerics_differ(a, {**a, "cpu": "Intel(R) Xeon(R) Processor", "mujoco": "4.0.1"}) == ["cpu", "mujoco"]
    assert numerics_differ(a, {**a, "cpu_features": a["cpu_features"] + " AVX512F"}) == ["cpu_features"]
    assert numerics_differ(a, None) == list(NUMERICS_KEYS)


def test_tally_counts_results_per_machine_and_warns_when_they_mix():
    a = machine_info()
    b = {**a, "cpu": "Intel(R) Xeon(R) Processor"}
    tally = tally_machines([a, b, a, None])
    assert [e["results"] for e in tally] == [2, 1, 1] and tally[0]["machine"] == a
    text = tally_text(tally)
    assert "(2 results)" in text and "Intel" in text and "not recorded" in text and "not bit-identical" in text
    assert "not bit-identical" not in tally_text(tally_machines([a, dict(a)]))
