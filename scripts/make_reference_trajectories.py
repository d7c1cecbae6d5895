"""Record the reference trajectories of ``jedp.evaluate.reference`` on this machine into tests/data.

Run after a change that is meant to move trajectories (a new MuJoCo, a physics change in v0 or v1: say so in
the commit), never to make a failing bit-for-bit test pass. References are kept per machine and versions
(CPU model, MuJoCo, numpy, torch); the tip paths of the first one recorded are the cross-host reference.

    PYTHONPATH=src python scripts/make_reference_trajectories.py
"""

from __future__ import annotations

import json
import os
from datetime import UTC, datetime
from pathlib import Path

from jedp.evaluate.reference import CASES, case_key, reference_trajectory
from jedp.runs.machine import machine_info, machine_line, numerics_key

OUT = Path(__file__).resolve().parents[1] / "tests" / "data" / "reference_trajectories.json"


def main() -> None:
    data = json.loads(OUT.read_text()) if OUT.exists() else {"machines": []}
    machine = machine_info()
    key = numerics_key(machine)
    cases = {}
    for env_id, probing in CASES:
        cases[case_key(env_id, probing)] = reference_trajectory(env_id, probing)
        print(case_key(env_id, probing), cases[case_key(env_id, probing)]["sha256"][:16])
    entry = {
        "numerics": key,
        "machine": machine_line(machine),
        "date": datetime.now(UTC).strftime("%Y-%m-%d"),
        "sha256": {c: v["sha256"] for c, v in cases.items()},
        "sha256_seen": {c: v["sha256_seen"] for c, v in cases.items()},
    }
    data["machines"] = [m for m in data["machines"] if m["numerics"] != key] + [entry]
    if "tip_mm" not in data or any(c not in data["tip_mm"] for c in cases):
        data["tip_mm"] = {c: v["tip_mm"] for c, v in cases.items()}
        data["tip_mm_made_on"] = machine_line(machine)
    OUT.parent.mkdir(parents=True, exist_ok=True)
    tmp = OUT.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(data, indent=1) + "\n")
    os.replace(tmp, OUT)
    print(f"wrote {OUT} ({len(data['machines'])} machine(s))")


if __name__ == "__main__":
    main()
