"""Training throughput: environment steps per second including PPO updates, PPO-RL vs JEDP-RL.

Both methods train with the same hyperparameters (jedp/data/ppo.yml) for ``--steps`` steps with each
vectorized-env kind in ``--vec-env`` (``thread``: `jedp train`'s default, ``subproc``: SB3's
SubprocVecEnv) and ``--n-envs`` envs. Every configuration runs ``--repeats`` times, interleaved (the
configurations take turns), so that slow phases of a shared VM hit all of them alike; the table reports
the median and the range. Targets of issue 3: >= 600 steps/s for PPO-RL and >= 200 for JEDP-RL on 2 cores.

Run: ``python benchmarks/train_throughput.py`` on an idle machine.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import platform
import shutil
import statistics
import tempfile
import time
from pathlib import Path

import mujoco

from jedp.train import TrainConfig, train

TARGET = {"ppo": 600, "jedp": 200}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=16384)
    cores = os.cpu_count() or 1
    ap.add_argument("--n-envs", type=int, nargs="+", default=[cores], help="env counts (default: the cores)")
    ap.add_argument("--vec-env", nargs="+", default=["thread", "subproc"], choices=["thread", "subproc", "dummy"])
    ap.add_argument("--methods", nargs="+", default=["ppo", "jedp"], choices=["ppo", "jedp"])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", default="benchmarks/results/train_throughput.md")
    args = ap.parse_args()
    configs = list(itertools.product(args.methods, args.vec_env, args.n_envs))
    rates: dict[tuple, list[float]] = {c: [] for c in configs}
    tmp = Path(tempfile.mkdtemp(prefix="jedp_bench_"))
    t_start = time.time()
    load_start = os.getloadavg()
    try:
        for rep in range(args.repeats):
            for method, vec_env, n_envs in configs:
                cfg = TrainConfig(
                    method=method,
                    steps=args.steps,
                    n_envs=n_envs,
                    vec_env=vec_env,
                    out=str(tmp),
                    checkpoint_every=10**9,
                )
                run = train(cfg, progress_bar=False, argv=["benchmark"])
                s = json.loads((run / "summary.json").read_text())
                rate = s["steps_per_s_this_session"]
                rates[(method, vec_env, n_envs)].append(rate)
                print(f"[{rep + 1}/{args.repeats}] {method} {vec_env} x{n_envs}: {rate} steps/s")
                shutil.rmtree(run, ignore_errors=True)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    rows = []
    for (method, vec_env, n_envs), r in rates.items():
        med = statistics.median(r)
        verdict = "meets" if med >= TARGET[method] else "MISSES"
        rows.append(
            f"| {method} | {vec_env} | {n_envs} | {args.steps} | {med:.0f} | {min(r):.0f}-{max(r):.0f} | "
            f">= {TARGET[method]} ({verdict}) |"
        )
    ratios = []
    for vec_env, n_envs in itertools.product(args.vec_env, args.n_envs):
        if "ppo" in args.methods and "jedp" in args.methods:
            p = statistics.median(rates[("ppo", vec_env, n_envs)])
            j = statistics.median(rates[("jedp", vec_env, n_envs)])
            ratios.append(f"PPO-RL / JEDP-RL, {vec_env} x{n_envs}: {p / j:.2f}.")
        if "thread" in args.vec_env and "subproc" in args.vec_env and vec_env == "thread":
            for method in args.methods:
                t = statistics.median(rates[(method, "thread", n_envs)])
                s = statistics.median(rates[(method, "subproc", n_envs)])
                ratios.append(f"{method}: thread / subproc, x{n_envs}: {t / s:.2f}.")
    lines = [
        "# Training throughput (env steps/s including PPO updates)",
        "",
        f"Machine: {platform.platform()}, {os.cpu_count()} CPUs, Python {platform.python_version()}, "
        f"MuJoCo {mujoco.__version__}. JEDP/Stomach-v0, hyperparameters jedp/data/ppo.yml (n_steps 512 per env, "
        f"10 epochs, batch 256), one torch thread. {args.repeats} interleaved repeats per row; load average "
        f"at start {load_start[0]:.2f}, benchmark wall time {(time.time() - t_start) / 60:.1f} min.",
        f"Command: `python benchmarks/train_throughput.py{_cli_suffix(ap, args)}`",
        "",
        "| method | vec env | envs | steps | steps/s (median) | range | target |",
        "|---|---|---|---|---|---|---|",
        *rows,
        "",
        *ratios,
        "",
        "`thread` (ThreadVecEnv, `jedp train`'s default) steps the envs in threads of the training process:",
        "each env's control period is one `mujoco.rollout` call that runs its 12 substeps with the GIL",
        "released. `subproc` is SB3's SubprocVecEnv (one process per env, pipes and pickling).",
        "JEDP-RL runs 5 probes + 1 return move of 20 ms each per RL step (36 MuJoCo steps instead of 12).",
    ]
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


def _cli_suffix(ap: argparse.ArgumentParser, args: argparse.Namespace) -> str:
    """The arguments that differ from the parser's defaults, so that the recorded command reproduces the table."""
    parts = []
    for key, value in vars(args).items():
        if value != ap.get_default(key):
            shown = " ".join(map(str, value)) if isinstance(value, list) else value
            parts.append(f" --{key.replace('_', '-')} {shown}")
    return "".join(parts)


if __name__ == "__main__":
    main()
