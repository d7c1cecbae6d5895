"""What batching JEDP-RL's physical probes into one MuJoCo call could save at most.

A physical-mode JEDP-RL step (``jedp.jacobian.JacobianExploration``, mode ``physical``) runs 7 ``physics.step``
calls: 5 probes and the return move of ``probe_substeps`` each, with an observation after each, then the action's
control period. Each call plans its controls in Python, runs one ``mujoco.rollout`` and a closing ``mj_forward``.
This times, from the same state and with collisions off (as the probes run outside contact):

- **separate**: the 6 probe-sized calls with an observation after each (what the wrapper does);
- **one call**: a single ``physics.step`` of the same 6 x ``probe_substeps`` substeps and one observation, the
  floor an exact batched implementation would approach (it would still need each probe's observation from the
  rollout's per-substep sensors);
- **action**: one control period with its observation, for scale.

Run: ``python benchmarks/probe_batching.py`` (one core; timings on this VM swing, compare the ratios).
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time
from pathlib import Path

import gymnasium as gym
import mujoco
import numpy as np

import jedp  # noqa: F401  (registers the envs)


def _timed(fn, env, snapshot, n: int) -> float:
    """Mean ms per call of ``fn`` over ``n`` calls, each from ``snapshot``."""
    total = 0.0
    for _ in range(n):
        env.restore_state(snapshot)
        t = time.perf_counter()
        fn()
        total += time.perf_counter() - t
    return 1e3 * total / n


def measure(env_id: str, n: int, repeats: int) -> dict[str, float]:
    env = gym.make(env_id).unwrapped
    env.reset(seed=0)
    for _ in range(20):  # leave the start pose: the tendons loaded, the shaft moving
        env.step(np.full(5, 0.2, np.float32))
    snapshot, phys, k = env.save_state(), env.physics, env.probe_substeps

    def separate() -> None:
        with phys.contacts_disabled():
            for _ in range(6):
                phys.step(k)
                env._observe()

    def one_call() -> None:
        with phys.contacts_disabled():
            phys.step(6 * k)
        env._observe()

    def action() -> None:
        phys.step()
        env._observe()

    cases = {"separate": separate, "one call": one_call, "action": action}
    runs: dict[str, list[float]] = {name: [] for name in cases}
    for _ in range(repeats):  # interleaved, so a drifting host shifts every case alike
        for name, fn in cases.items():
            runs[name].append(_timed(fn, env, snapshot, n))
    env.close()
    out = {name: statistics.median(v) for name, v in runs.items()}
    out["probe substeps"] = k
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--envs", nargs="+", default=["JEDP/Stomach-v0", "JEDP/Stomach-v1"])
    ap.add_argument("--calls", type=int, default=200, help="timed calls per case and repeat")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--cpu", type=int, default=None, help="pin to this CPU (Linux)")
    ap.add_argument("--out", default="benchmarks/results/probe_batching.md")
    args = ap.parse_args()
    if args.cpu is not None:
        os.sched_setaffinity(0, {args.cpu})
    rows = []
    for env_id in args.envs:
        r = measure(env_id, args.calls, args.repeats)
        saved = r["separate"] - r["one call"]
        step = r["separate"] + r["action"]
        rows.append(
            f"| {env_id} | {r['probe substeps']:.0f} | {r['separate']:.2f} | {r['one call']:.2f} | {r['action']:.2f} "
            f"| {saved:.2f} | {saved / step:.0%} |"
        )
        print(rows[-1], flush=True)
    lines = [
        "# Batching JEDP-RL's physical probes: the most it could save",
        "",
        f"Machine: {platform.platform()}, {os.cpu_count()} CPUs, Python {platform.python_version()}, MuJoCo "
        f"{mujoco.__version__}; {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; load average at the end "
        f"{os.getloadavg()[0]:.2f}. Medians of {args.repeats} interleaved repeats of {args.calls} calls each, from "
        "the same state (20 steps of actuation 0.2 after reset, seed 0), collisions off for the probes.",
        f"Command: `python benchmarks/probe_batching.py --calls {args.calls} --repeats {args.repeats}"
        + (f" --cpu {args.cpu}" if args.cpu is not None else "")
        + "`",
        "",
        "| env | substeps per probe | 6 probe calls + observations [ms] | one call of the same substeps [ms] "
        "| action period + observation [ms] | saved at most [ms] | of a JEDP-RL step (probes + action) |",
        "|---|---:|---:|---:|---:|---:|---:|",
        *rows,
        "",
        "The saving is the per-call Python (control planning, the rollout call) and 5 of the 6 closing",
        "`mj_forward`s and observations. An exact batched implementation still needs each probe's observation,",
        "from the rollout's per-substep sensors, so it would save less than this.",
    ]
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
