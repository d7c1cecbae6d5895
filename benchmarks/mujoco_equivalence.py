"""Do the committed v1 policies mean the same on two MuJoCo versions? Table I re-evaluated on one host.

The 5-seed v1 study's PPO-RL and JEDP-RL policies (every seed) are evaluated in Table I (Stomach-v1,
targetlist_B, 10,000 steps, evaluation seed 1000 + seed, as the study does) under the MuJoCo that this
process imports; each version's results go into ``results/mujoco_equivalence/<version>.json``, and
``--render`` writes the table: each seed's SR on each version, the change, and the seed-to-seed spread
it should be set beside.

The study's models are not all in git (``docs/study_v1/runs`` keeps seed 0): the full folder is
``reports/study_v1`` of the machine that ran it. Run both versions on the same host, for instance with the
other version installed beside the venv's (``pip install --no-deps --target /tmp/mj40 mujoco==4.0.1``):

    PYTHONPATH=src python benchmarks/mujoco_equivalence.py --study reports/study_v1
    PYTHONPATH=/tmp/mj40:src python benchmarks/mujoco_equivalence.py --study reports/study_v1
    PYTHONPATH=src python benchmarks/mujoco_equivalence.py --render
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import statistics  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from datetime import UTC, datetime  # noqa: E402
from pathlib import Path  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results"
OUT_DIR = RESULTS / "mujoco_equivalence"
OUT_MD = RESULTS / "mujoco_equivalence.md"
METHODS = {"ppo": "PPO-RL", "jedp": "JEDP-RL"}


def evaluate(study: Path, seeds: list[int], methods: list[str], steps: int) -> None:
    import mujoco

    from jedp.evaluate.evaluate import evaluate_run
    from jedp.runs.machine import machine_info
    from jedp.study.grid import EVAL_SEED_OFFSET, train_key

    state = json.loads((study / "state.json").read_text())
    root = study.parent.parent  # state.json names runs relative to the project root (reports/<study>/runs/...)
    out = OUT_DIR / f"{mujoco.__version__}.json"
    entry = json.loads(out.read_text()) if out.exists() else {"results": {}}
    entry["machine"] = machine_info()
    for method in methods:
        for seed in seeds:
            run = root / state["runs"][train_key(method, seed)]
            t = time.perf_counter()
            with tempfile.TemporaryDirectory() as tmp:
                res = evaluate_run(
                    run,
                    target_list="B",
                    total_steps=steps,
                    seed=EVAL_SEED_OFFSET + seed,
                    out=Path(tmp) / "eval.json",
                    progress=False,
                )
            o = res["overall"]
            entry["results"][f"{method}_s{seed}"] = {
                "run": run.name,
                "SR": o["SR"],
                "AE": o["AE"],
                "NS": o["NS"],
                "episodes": o["episodes"],
                "wall_s": round(time.perf_counter() - t, 1),
            }
            print(f"mujoco {mujoco.__version__} {method} s{seed}: SR {o['SR']:.1f} over {o['episodes']} episodes")
            entry["date"] = datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")
            out.parent.mkdir(parents=True, exist_ok=True)
            tmp_path = out.with_suffix(".json.tmp")
            tmp_path.write_text(json.dumps(entry, indent=1))
            os.replace(tmp_path, out)


def committed_sr(study: Path, method: str, seed: int) -> float | None:
    path = study / "evals" / f"table1_{method}_s{seed}.json"
    return json.loads(path.read_text())["overall"]["SR"] if path.exists() else None


def _change_sd(a: dict, b: dict) -> float:
    """Binomial SD (points) of the difference of two independent SR estimates at the runs' pooled rate."""
    p = (a["SR"] + b["SR"]) / 200.0
    n = (a["episodes"] + b["episodes"]) / 2.0
    return 100.0 * (2.0 * p * (1.0 - p) / n) ** 0.5


def render(committed: Path) -> None:
    import numpy as np

    from jedp.report.stats import t_interval
    from jedp.runs.machine import machine_line

    data = {p.stem: json.loads(p.read_text()) for p in OUT_DIR.glob("*.json")}
    versions = sorted(data, key=lambda v: tuple(int(x) for x in v.split(".")))
    if len(versions) < 2:
        raise SystemExit(f"{OUT_DIR} holds {versions}: evaluate on two MuJoCo versions first")
    old, new = versions[0], versions[-1]
    lines = [
        "# Committed v1 policies on two MuJoCo versions (Table I, same host)",
        "",
        "Command: `PYTHONPATH=<mujoco overlay>:src python benchmarks/mujoco_equivalence.py --study reports/study_v1`"
        " once per version, then `--render`. Table I: Stomach-v1, targetlist_B, 10,000 steps, evaluation seed"
        " 1000 + seed, the study's own evaluation.",
        "",
    ]
    for v in versions:
        lines.append(f"* MuJoCo {v}: {machine_line(data[v]['machine'])} ({data[v].get('date', '?')})")
    same_cpu = len({data[v]["machine"]["cpu"] for v in versions}) == 1
    lines += [
        f"* Same CPU model for both: {'yes' if same_cpu else 'NO: the comparison mixes hosts'}.",
        "* Committed: `docs/study_v1/evals` (MuJoCo 4.0.1, made on the study's host, an Intel Xeon: the"
        " evaluations predate machine records; the benchmark files committed with the study name its CPU).",
        "",
        f"| method | seed | SR committed | SR {old} | SR {new} | change {old} → {new} (points) "
        "| binomial SD of a change (points) |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    summary = []
    for method, label in METHODS.items():
        changes, srs_old, sds, same_as_committed = [], [], [], []
        seeds = sorted(
            int(k.split("_s")[1])
            for k in data[old]["results"]
            if k.startswith(method + "_s") and k in data[new]["results"]
        )
        for seed in seeds:
            a, b = data[old]["results"][f"{method}_s{seed}"], data[new]["results"][f"{method}_s{seed}"]
            c = committed_sr(committed, method, seed)
            if c is not None:
                same_as_committed.append(abs(c - a["SR"]) < 1e-9)
            changes.append(b["SR"] - a["SR"])
            srs_old.append(a["SR"])
            sds.append(_change_sd(a, b))
            lines.append(
                f"| {label} | {seed} | {'' if c is None else f'{c:.1f}'} | {a['SR']:.1f} | {b['SR']:.1f} |"
                f" {b['SR'] - a['SR']:+.1f} | {sds[-1]:.1f} |"
            )
        if len(seeds) >= 2:
            lo, hi = t_interval(np.array(changes))
            summary.append(
                f"* {label}: |change| mean {statistics.fmean(abs(x) for x in changes):.1f} points, largest"
                f" {max(abs(x) for x in changes):.1f}, mean change {statistics.fmean(changes):+.1f}"
                f" [{lo:+.1f}, {hi:+.1f}] (95 % t-interval over seeds); seed-to-seed SD"
                f" of SR on {old}: {statistics.stdev(srs_old):.1f} points ({len(seeds)} seeds); |change| / binomial SD:"
                f" {', '.join(f'{abs(x) / sd:.1f}' for x, sd in zip(changes, sds, strict=True))}."
                f" The committed evaluation (another host, {old}) equals this host's {old} one for"
                f" {sum(same_as_committed)} of {len(same_as_committed)} seeds."
            )
    lines += [
        "",
        *summary,
        "* Binomial SD of a change: sqrt(2 p (1 - p) / n) with p the mean SR of the two runs and n their mean"
        " episode count: how much two independent draws of the same policy's episodes would differ. Each"
        " contact-rich episode is path-dependent, so a different last bit (another MuJoCo, another CPU) re-draws"
        " which episodes succeed: a change of about this size is what such a re-draw gives, not a change of physics.",
        "",
    ]
    OUT_MD.write_text("\n".join(lines))
    print(OUT_MD.read_text())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--study", type=Path, default=Path("reports/study_v1"), help="(default: %(default)s)")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4], help="(default: %(default)s)")
    ap.add_argument("--methods", nargs="+", default=list(METHODS), choices=list(METHODS))
    ap.add_argument("--steps", type=int, default=10_000, help="(default: %(default)s)")
    ap.add_argument("--render", action="store_true", help="write the table from the stored results")
    ap.add_argument("--committed", type=Path, default=Path("docs/study_v1"), help="(default: %(default)s)")
    args = ap.parse_args()
    if args.render:
        render(args.committed)
    else:
        evaluate(args.study, args.seeds, args.methods, args.steps)


if __name__ == "__main__":
    main()
