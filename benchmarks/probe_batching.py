"""Batched physical probes: what one rollout per probing saves in a JEDP-RL step.

A physical-mode JEDP-RL step (``jedp.jacobian.JacobianExploration``, mode ``physical``) runs its 5 probes and the
return move, each ``probe_substeps`` long with an observation after it, then the action's control period.
``EndoscopeEnv.probe_sequence`` runs a collision-free probing as **one** ``mujoco.rollout`` call
(``EndoscopePhysics.step_increments``; the same numbers bit for bit, ``tests/test_probe_batching.py``) instead
of 6 calls, each with its control planning and closing ``mj_forward``. This times, with the probes'
collisions off:

- **one by one** (``EndoscopeEnv.batch_probes = False``): the wrapper's probing, 6 calls;
- **batched**: the same probing, one call;
- **floor**: a single ``physics.step`` of the same 6 x ``probe_substeps`` substeps and one observation, what no
  exact version can beat (it reads no probe's observation);
- **action**: one control period with its observation, for scale;

all from the same state (20 steps of actuation 0.2 after reset), and then whole JEDP-RL steps of the wrapped
env under uniformly random actions (where probes that start in contact keep collisions on and run one by one).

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
from jedp.envs.endoscope_env import EndoscopeEnv
from jedp.jacobian import JacobianExploration


def _timed(fn, env, snapshot, n: int) -> float:
    """Mean ms per call of ``fn`` over ``n`` calls, each from ``snapshot``."""
    total = 0.0
    for _ in range(n):
        env.restore_state(snapshot)
        t = time.perf_counter()
        fn()
        total += time.perf_counter() - t
    return 1e3 * total / n


def _set_batching(on: bool) -> None:
    EndoscopeEnv.batch_probes = on


def measure_probing(env_id: str, n: int, repeats: int) -> dict[str, float]:
    wrapper = JacobianExploration(gym.make(env_id), probe_contacts=False)
    env = wrapper.unwrapped
    obs, _ = wrapper.reset(seed=0)
    for _ in range(20):  # leave the start pose: the tendons loaded, the shaft moving
        obs, *_ = wrapper.step(np.full(5, 0.2, np.float32))
    obs = obs[: env.layout.dim]
    snapshot, phys, k = env.save_state(), env.physics, env.probe_substeps

    def one_by_one() -> None:
        _set_batching(False)
        wrapper.probe_observation_changes(obs)

    def batched() -> None:
        _set_batching(True)
        wrapper.probe_observation_changes(obs)

    def floor() -> None:
        with phys.contacts_disabled():
            phys.step(6 * k)
        env._observe()

    def action() -> None:
        phys.step()
        env._observe()

    cases = {"one by one": one_by_one, "batched": batched, "floor": floor, "action": action}
    runs: dict[str, list[float]] = {name: [] for name in cases}
    for _ in range(repeats):  # interleaved, so a drifting host shifts every case alike
        for name, fn in cases.items():
            runs[name].append(_timed(fn, env, snapshot, n))
    _set_batching(True)
    wrapper.close()
    out = {name: statistics.median(v) for name, v in runs.items()}
    out["probe substeps"] = k
    return out


def measure_steps(env_id: str, steps: int, repeats: int) -> dict[str, float]:
    """JEDP-RL steps/s under random actions with batching on and off (interleaved), and the batched share."""
    rates: dict[bool, list[float]] = {True: [], False: []}
    batched_share = 0.0
    for r in range(repeats):
        for on in (False, True):
            _set_batching(on)
            wrapper = JacobianExploration(gym.make(env_id))
            wrapper.reset(seed=r)
            wrapper.action_space.seed(r)
            calls = [0, 0]  # probings, batched ones
            phys = wrapper.unwrapped.physics
            original = phys.step_increments

            def counted(*a, _orig=original, _calls=calls):
                _calls[1] += 1
                return _orig(*a)

            phys.step_increments = counted
            t = time.perf_counter()
            for _ in range(steps):
                _, _, term, trunc, info = wrapper.step(wrapper.action_space.sample())
                calls[0] += int(info["probed"])
                if term or trunc:
                    wrapper.reset()  # which probes too
                    calls[0] += 1
            rates[on].append(steps / (time.perf_counter() - t))
            if on:
                batched_share += calls[1] / max(calls[0], 1) / repeats
            wrapper.close()
    _set_batching(True)
    return {
        "off": statistics.median(rates[False]),
        "on": statistics.median(rates[True]),
        "ratio": statistics.median(b / a for a, b in zip(rates[False], rates[True], strict=True)),
        "share": batched_share,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--envs", nargs="+", default=["JEDP/Stomach-v0", "JEDP/Stomach-v1"])
    ap.add_argument("--calls", type=int, default=200, help="timed probings per case and repeat")
    ap.add_argument("--steps", type=int, default=1000, help="JEDP-RL steps per setting and repeat")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--cpu", type=int, default=None, help="pin to this CPU (Linux)")
    ap.add_argument("--out", default="benchmarks/results/probe_batching.md")
    args = ap.parse_args()
    if args.cpu is not None:
        os.sched_setaffinity(0, {args.cpu})
    probing, stepping = [], []
    for env_id in args.envs:
        r = measure_probing(env_id, args.calls, args.repeats)
        step_before = r["one by one"] + r["action"]
        probing.append(
            f"| {env_id} | {r['probe substeps']:.0f} | {r['one by one']:.2f} | {r['batched']:.2f} | {r['floor']:.2f} "
            f"| {r['action']:.2f} | {(r['one by one'] - r['batched']) / step_before:.0%} "
            f"| {(r['one by one'] - r['floor']) / step_before:.0%} |"
        )
        print(probing[-1], flush=True)
        s = measure_steps(env_id, args.steps, args.repeats)
        stepping.append(f"| {env_id} | {s['share']:.0%} | {s['off']:.0f} | {s['on']:.0f} | {s['ratio']:.2f} |")
        print(stepping[-1], flush=True)
    lines = [
        "# Batched physical probes in JEDP-RL",
        "",
        f"Machine: {platform.platform()}, {os.cpu_count()} CPUs, Python {platform.python_version()}, MuJoCo "
        f"{mujoco.__version__}; {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; load average at the end "
        f"{os.getloadavg()[0]:.2f}. Medians of {args.repeats} interleaved repeats.",
        f"Command: `python benchmarks/probe_batching.py --calls {args.calls} --steps {args.steps} --repeats "
        f"{args.repeats}" + (f" --cpu {args.cpu}" if args.cpu is not None else "") + "`",
        "",
        f"**One probing** (5 probes and the return move, collisions off), {args.calls} calls from the same state "
        "(20 steps of actuation 0.2 after reset, seed 0), ms per call:",
        "",
        "| env | substeps per probe | one by one | batched | floor (one step, one observation) | action period "
        "| batched saves, of a JEDP-RL step | floor would save |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
        *probing,
        "",
        f"**Whole JEDP-RL steps** (`JacobianExploration` defaults, uniformly random actions, {args.steps} steps per "
        "setting and repeat); probings that start in contact keep collisions on and run one by one:",
        "",
        "| env | probings batched | steps/s one by one | steps/s batched | batched / one by one |",
        "|---|---:|---:|---:|---:|",
        *stepping,
    ]
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
