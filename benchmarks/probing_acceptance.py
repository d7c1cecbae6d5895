"""The probing issue's acceptance: resolved-rate control on each probing, in Table I, with and without tip noise.

Each controller (``jedp.controllers``: ``jacobian`` rewinds its probes, an oracle; the others probe on the robot,
as a real endoscope can) runs Table I's sequence of Stomach-v1 (targetlist B, ``--steps`` decisions, evaluation
seed 1000: the study's seed-0 sequence) at each ``--tip-noise-mm`` level, through ``jedp.evaluate``. The table
gives SR, AE, NS, the probes' tip path per decision and the probing's simulated time per decision (probe
periods x 20 ms: the paper's scheme and both realizable ones use six). Evaluation JSONs go to ``--evals``
(each reused when present: the run resumes); the table to ``--out``.

    python benchmarks/probing_acceptance.py
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from jedp.runs.machine import machine_info, machine_line

CONTROLLERS = ("jacobian", "jacobian-physical", "jacobian-loop", "jacobian-multiplexed")
REALIZABLE = {"jacobian": "no (rewound probes: an oracle)"}
#: Probe periods per decision: five moves and the return, for the paper's scheme and both realizable probings;
#: the rewound oracle's probes cost no simulated time.
PROBE_PERIODS = {"jacobian": 0, "jacobian-physical": 6, "jacobian-loop": 6, "jacobian-multiplexed": 6}


def evaluate(name: str, noise: float, steps: int, seed: int, folder: Path) -> dict:
    from jedp.evaluate.evaluate import evaluate_controller

    out = folder / f"{name}__noise{noise:g}.json"
    if out.exists():
        return json.loads(out.read_text())
    return evaluate_controller(
        name,
        env_id="JEDP/Stomach-v1",
        target_list="B",
        total_steps=steps,
        tip_noise_mm=noise or None,
        seed=seed,
        out=out,
        progress=True,
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--controllers", nargs="+", default=list(CONTROLLERS))
    ap.add_argument("--tip-noise-mm", nargs="+", type=float, default=[0.0, 0.14])
    ap.add_argument("--steps", type=int, default=10_000)
    ap.add_argument("--seed", type=int, default=1000)
    ap.add_argument("--evals", default="benchmarks/results/probing_acceptance_evals")
    ap.add_argument("--out", default="benchmarks/results/probing_acceptance.md")
    args = ap.parse_args()
    folder = Path(args.evals)
    folder.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    rows = []
    for noise in args.tip_noise_mm:
        for name in args.controllers:
            res = evaluate(name, noise, args.steps, args.seed, folder)
            m = res["overall"]
            decisions = max(1, sum(e["steps"] for e in res["episodes"]))
            probe_mm = sum(e["probe_path_mm"] for e in res["episodes"]) / decisions
            rows.append(
                f"| {noise:g} | `{name}` | {REALIZABLE.get(name, 'yes')} | {m['SR']:.1f} | {m['episodes']} | "
                f"{m['AE']:.2f} | {m['NS']:.1f} | {probe_mm:.2f} | {PROBE_PERIODS.get(name, 0) * 20} |"
            )
            print(rows[-1], flush=True)
    lines = [
        "# Probing acceptance: resolved-rate control on each probing, Table I of Stomach-v1",
        "",
        f"Machine: {machine_line(machine_info())}; {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; this call "
        f"{(time.time() - t0) / 60:.1f} min (evaluations in `{args.evals}` are reused).",
        f"Command: `python {' '.join(sys.argv)}`",
        "",
        f"Table I's sequence: targetlist B, {args.steps} decisions, evaluation seed {args.seed}. Tip noise: Gaussian "
        "SD "
        "per axis (mm) on every tip the controller observes (its probes and its error; `EndoscopeEnv.read_tip_mm`). "
        "SR: tip within 3 mm; AE: final error of every episode; NS over successes; probe path: the probes' own tip "
        "motion per decision; probing time: simulated time of the probes per decision (20 ms per probe period).",
        "",
        "| tip noise [mm] | controller | realizable | SR [%] | episodes | AE [mm] | NS | probe path [mm / decision] "
        "| probing time [ms / decision] |",
        "|---:|---|---|---:|---:|---:|---:|---:|---:|",
        *rows,
        "",
    ]
    Path(args.out).write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
