"""Training SR over steps for groups of runs: a table per 10k-step window and a figure of the group means.

For comparing how fast learners with different inputs learn on the same env (for instance PPO-RL, PPO-RL with 75
noise inputs and JEDP-RL on the oracle J), from their run folders' ``episodes.csv`` alone: nothing is trained or
evaluated. Each group is ``LABEL=RUN_DIR[,RUN_DIR...]``; a run folder may be a glob.

Run: ``python benchmarks/training_curves.py "PPO-RL=docs/study_v1/runs/JEDP-Stomach-v1__ppo__[012]__*" ...
--out benchmarks/results/input_width.md``.
"""

from __future__ import annotations

import argparse
import glob
import sys
import time
from pathlib import Path

import numpy as np

from jedp.report.study_data import curve, run_learning
from jedp.runs.machine import machine_info, machine_line

WINDOW = 10_000


def parse_group(text: str) -> tuple[str, list[str]]:
    label, _, runs = text.partition("=")
    if not runs:
        raise SystemExit(f"a group is LABEL=RUN_DIR[,RUN_DIR...], got {text!r}")
    found = sorted(r for pattern in runs.split(",") for r in (glob.glob(pattern) or [pattern]))
    missing = [r for r in found if not (Path(r) / "episodes.csv").exists()]
    if missing:
        raise SystemExit(f"group {label!r}: no episodes.csv in {', '.join(missing)}")
    return label, found


def windows(run: str, budget: int) -> list[float]:
    steps, success = curve(run, "success")
    out = []
    for hi in range(WINDOW, budget + 1, WINDOW):
        pick = (steps > hi - WINDOW) & (steps <= hi)
        out.append(float(success[pick].mean()) if pick.any() else float("nan"))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("groups", nargs="+", help="LABEL=RUN_DIR[,RUN_DIR...] (globs allowed)")
    ap.add_argument("--budget", type=int, default=80_000, help="steps the windows cover")
    ap.add_argument("--title", default="Training SR by 10k-step window")
    ap.add_argument("--out", default="benchmarks/results/training_curves.md")
    args = ap.parse_args()
    groups = [parse_group(g) for g in args.groups]
    heads = [f"{(hi - WINDOW) // 1000}-{hi // 1000}k" for hi in range(WINDOW, args.budget + 1, WINDOW)]
    lines = [
        f"# {args.title}",
        "",
        f"Made on: {machine_line(machine_info())}; {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}.",
        f"Command: `python {' '.join(sys.argv)}`",
        "",
        "Share of successful training episodes (stochastic policy) per window of environment steps; final: the "
        "mean smoothed training SR over the last 20 % of steps (`jedp.runs.learning`), the statistics issue's "
        "plateau level. Each run's machine is in its `config.yaml`.",
        "",
        "| group | run | " + " | ".join(heads) + " | final |",
        "|---|---|" + "---:|" * (len(heads) + 1),
    ]
    means = {}
    for label, runs in groups:
        rows = []
        for run in runs:
            w = windows(run, args.budget)
            rows.append(w)
            final = run_learning(run)
            lines.append(
                f"| {label} | `{Path(run).name}` | "
                + " | ".join("-" if np.isnan(x) else f"{100 * x:.0f}" for x in w)
                + f" | {100 * final.plateau:.1f} |"
            )
        means[label] = np.nanmean(np.array(rows), axis=0)
        lines.append(
            f"| **{label}**, mean of {len(runs)} | | " + " | ".join(f"**{100 * x:.0f}**" for x in means[label]) + " | |"
        )
    from jedp.report.study_figures import plt

    fig, ax = plt.subplots(figsize=(7, 4))
    centres = np.arange(WINDOW, args.budget + 1, WINDOW) - WINDOW / 2
    for label, m in means.items():
        ax.plot(centres, 100 * m, marker="o", label=label)
    ax.set_xlabel("environment steps")
    ax.set_ylabel("training SR per 10k-step window [%]")
    ax.set_title(args.title, fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    out = Path(args.out)
    fig.savefig(out.with_suffix(".png"), dpi=110)
    lines += ["", f"![training SR]({out.with_suffix('.png').name})", ""]
    out.write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
