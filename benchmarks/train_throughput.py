"""Training throughput: environment steps per second including PPO updates, PPO-RL vs JEDP-RL.

Both methods train with the same hyperparameters (jedp/data/ppo.yml) and ``--n-envs`` SubprocVecEnv
workers for ``--steps`` steps, measured in one run of this script so the ratio is fair.
Targets of issue 3: >= 600 steps/s for PPO-RL and >= 200 for JEDP-RL on 2 cores.

Run: ``python benchmarks/train_throughput.py`` on an idle machine.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import tempfile
from pathlib import Path

import mujoco

from jedp.train import TrainConfig, train


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=16384)
    cores = os.cpu_count() or 1
    ap.add_argument(
        "--n-envs",
        type=int,
        nargs="+",
        default=[cores, 2 * cores],
        help="worker counts to time (default: the cores, which is `jedp train`'s default, and twice that)",
    )
    ap.add_argument("--out", default="benchmarks/results/train_throughput.md")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="jedp_bench_"))
    rows = []
    try:
        for n_envs in args.n_envs:
            for method in ("ppo", "jedp"):
                cfg = TrainConfig(method=method, steps=args.steps, n_envs=n_envs, out=str(tmp), checkpoint_every=10**9)
                run = train(cfg, progress_bar=False, argv=["benchmark"])
                s = json.loads((run / "summary.json").read_text())
                rows.append(
                    (method, n_envs, s["num_timesteps"], s["wall_s_this_session"], s["steps_per_s_this_session"])
                )
                print(f"{method} x{n_envs}: {s['steps_per_s_this_session']} steps/s")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    target = {"ppo": 600, "jedp": 200}
    lines = [
        "# Training throughput (env steps/s including PPO updates)",
        "",
        f"Machine: {platform.platform()}, {os.cpu_count()} CPUs, Python {platform.python_version()}, "
        f"MuJoCo {mujoco.__version__}. SubprocVecEnv, {args.steps} steps per run, one torch thread, "
        "JEDP/Stomach-v0, hyperparameters jedp/data/ppo.yml (n_steps 512 per env, 10 epochs, batch 256).",
        "Command: `python benchmarks/train_throughput.py`",
        "",
        "| method | workers | steps | wall s | steps/s | target |",
        "|---|---|---|---|---|---|",
        *[f"| {m} | {k} | {n} | {w:.1f} | {r:.0f} | >= {target[m]} |" for m, k, n, w, r in rows],
        "",
        *[
            f"Ratio PPO-RL / JEDP-RL with {rows[i][1]} workers: {rows[i][4] / rows[i + 1][4]:.2f}."
            for i in range(0, len(rows), 2)
        ],
        "JEDP-RL runs 5 probes + 1 return move of 20 ms each per RL step (36 MuJoCo steps instead of 12).",
        "With one worker per core the main process's policy forward pass (~0.3 ms) leaves the cores idle;",
        "two workers per core hide it.",
    ]
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
