"""Training throughput against the physics bound: PPO-RL and JEDP-RL, on JEDP/Stomach-v0 and -v1.

For each env and method, measured in one run (this VM's timings swing +-30 % between runs, so compare the
ratios):

- **bound**: the summed rate of ``--cores`` single-env processes stepping at the same time, with random
  actions through the method's own env stack (the plain env for PPO-RL, ``JacobianExploration`` around it
  for JEDP-RL). Two vCPUs do not scale perfectly, so this is lower than ``cores`` x one process alone,
  which is reported beside it.
- **training**: ``jedp train`` (``jedp.train.train``) with each of ``--n-envs`` env counts on the given
  vectorized env, env steps per second of the whole run including PPO's updates. ``--rollout-size R`` keeps
  the steps per PPO update at R whatever the env count (``n_steps = R / envs``, written to a copy of
  jedp/data/ppo.yml); without it every env collects ppo.yml's ``n_steps``.
- **ratio**: training / bound, each training against the mean of the bounds measured just before and just after
  it (the host's speed drifts within minutes). Issue 12's goals: PPO-RL >= 0.6, JEDP-RL >= 0.5.

Every configuration runs ``--repeats`` times, interleaved, and the table reports medians (and ranges).

Run: ``python benchmarks/train_throughput.py`` on an idle machine.
"""

from __future__ import annotations

import argparse
import itertools
import json
import multiprocessing as mp
import os
import platform
import shutil
import statistics
import tempfile
import time
from pathlib import Path

import mujoco

GOAL = {"ppo": 0.6, "jedp": 0.5}


def _step_env(env_id: str, method: str, seconds: float, seed: int, barrier, out) -> None:
    """One process: build the method's env, wait for the others, step random actions for ``seconds``."""
    import gymnasium as gym
    import numpy as np

    import jedp  # noqa: F401  (registers the envs)
    from jedp.methods import get_method
    from jedp.runs.config import default_jacobian_settings

    env = get_method(method).wrap(gym.make(env_id), default_jacobian_settings())
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    space = env.action_space
    actions = rng.uniform(space.low, space.high, (4096, *space.shape)).astype(np.float32)
    for a in actions[:20]:  # warm-up: caches, first resets
        if any(env.step(a)[2:4]):
            env.reset()
    barrier.wait()
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        _, _, term, trunc, _ = env.step(actions[n % len(actions)])
        n += 1
        if term or trunc:
            env.reset()
    out.put(n / (time.perf_counter() - t0))
    env.close()


def summed_rate(target, args_of: list[tuple]) -> float:
    """Start one spawned process per ``args_of`` entry, running ``target(*args, barrier, out)``, which waits at
    the barrier with the others and puts its steps/s on ``out``; return the sum."""
    ctx = mp.get_context("spawn")
    barrier, out = ctx.Barrier(len(args_of)), ctx.Queue()
    procs = [ctx.Process(target=target, args=(*args, barrier, out)) for args in args_of]
    for p in procs:
        p.start()
    rates = [out.get(timeout=600) for _ in procs]
    for p in procs:
        p.join()
    return sum(rates)


def env_rate(env_id: str, method: str, processes: int, seconds: float) -> float:
    """Summed steps/s of ``processes`` single-env processes stepping at the same time."""
    return summed_rate(_step_env, [(env_id, method, seconds, 100 + i) for i in range(processes)])


def hyperparams_with_rollout(n_envs: int, rollout_size: int, tmp: Path) -> str:
    """A copy of jedp/data/ppo.yml whose ``n_steps`` makes ``rollout_size`` steps per update with ``n_envs``."""
    import yaml

    from jedp.train.hyperparams import DEFAULT_HYPERPARAMS

    if rollout_size % n_envs:
        raise SystemExit(f"--rollout-size {rollout_size} is not a multiple of {n_envs} envs")
    table = yaml.safe_load(DEFAULT_HYPERPARAMS.read_text())
    for entry in table.values():
        entry["n_steps"] = rollout_size // n_envs
    path = tmp / f"ppo_{n_envs}x{rollout_size // n_envs}.yml"
    path.write_text(yaml.safe_dump(table))
    return str(path)


def train_rate(
    env_id: str,
    method: str,
    steps: int,
    n_envs: int,
    vec_env: str,
    tmp: Path,
    rollout: str = "lockstep",
    rollout_size: int | None = None,
) -> float:
    from jedp.train import TrainConfig, train

    hyperparams = hyperparams_with_rollout(n_envs, rollout_size, tmp) if rollout_size else None
    cfg = TrainConfig(
        hyperparams=hyperparams,
        rollout=rollout,
        method=method,
        env_id=env_id,
        steps=steps,
        n_envs=n_envs,
        vec_env=vec_env,
        out=str(tmp),
        checkpoint_every=10**9,
        checkpoint_every_s=1e9,
    )
    run = train(cfg, progress_bar=False, argv=["benchmark"])
    rate = json.loads((run / "summary.json").read_text())["steps_per_s_this_session"]
    shutil.rmtree(run, ignore_errors=True)
    return float(rate)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    cores = os.cpu_count() or 1
    ap.add_argument("--envs", nargs="+", default=["JEDP/Stomach-v0", "JEDP/Stomach-v1"])
    ap.add_argument("--methods", nargs="+", default=["ppo", "jedp"], choices=["ppo", "jedp"])
    ap.add_argument("--steps", type=int, default=16384, help="steps of each training (PPO-RL; JEDP-RL: a third)")
    ap.add_argument("--n-envs", type=int, nargs="+", default=[cores], help="env counts to train with")
    ap.add_argument(
        "--rollout-size",
        type=int,
        default=None,
        help="steps per PPO update whatever the env count (default: ppo.yml's n_steps per env)",
    )
    ap.add_argument(
        "--vec-env",
        nargs="+",
        default=["thread"],
        choices=["thread", "subproc", "dummy"],
        help="vectorized envs to train with (async + subproc: actor processes, jedp.train.async_rollouts)",
    )
    ap.add_argument(
        "--rollouts",
        nargs="+",
        default=["lockstep", "async"],
        choices=["lockstep", "async"],
        help="rollout collections to time (jedp train --rollout), each against the same bound",
    )
    ap.add_argument(
        "--pairs",
        nargs="+",
        default=None,
        metavar="ROLLOUT:VECENV",
        help="time only these rollout / vec env pairs (e.g. lockstep:thread async:subproc) instead of every "
        "combination of --rollouts and --vec-env",
    )
    ap.add_argument("--cores", type=int, default=cores, help="processes of the bound")
    ap.add_argument("--seconds", type=float, default=10.0, help="stepping time of each bound measurement")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--out", default="benchmarks/results/train_throughput.md")
    args = ap.parse_args()
    configs = list(itertools.product(args.envs, args.methods))
    bound: dict[tuple, list[float]] = {c: [] for c in configs}
    single: dict[tuple, list[float]] = {c: [] for c in configs}
    pairs = [tuple(p.split(":")) for p in args.pairs or []] or list(itertools.product(args.rollouts, args.vec_env))
    for pair in pairs:
        if len(pair) != 2 or pair[0] not in ("lockstep", "async") or pair[1] not in ("thread", "subproc", "dummy"):
            raise SystemExit(f"--pairs takes ROLLOUT:VECENV (lockstep|async : thread|subproc|dummy), got {pair}")
    variants = [(n, r, v) for n in args.n_envs for r, v in pairs]
    trained: dict[tuple, list[float]] = {(*c, *v): [] for c in configs for v in variants}
    ratios: dict[tuple, list[float]] = {(*c, *v): [] for c in configs for v in variants}
    tmp = Path(tempfile.mkdtemp(prefix="jedp_bench_"))
    t_start, load_start = time.time(), os.getloadavg()
    try:
        for rep in range(args.repeats):
            for env_id, method in configs:
                c = (env_id, method)
                single[c].append(env_rate(env_id, method, 1, args.seconds))
                bound[c].append(env_rate(env_id, method, args.cores, args.seconds))
                steps = args.steps if method == "ppo" else max(2048, args.steps // 3)
                for n, r, v in variants:
                    rate = train_rate(env_id, method, steps, n, v, tmp, r, args.rollout_size)
                    trained[(*c, n, r, v)].append(rate)
                    # A bound after every training: its ratio is against the bounds just before and after it,
                    # since this host's speed drifts by tens of percent within minutes.
                    before = bound[c][-1]
                    bound[c].append(env_rate(env_id, method, args.cores, args.seconds))
                    ratios[(*c, n, r, v)].append(rate / statistics.mean([before, bound[c][-1]]))
                print(
                    f"[{rep + 1}/{args.repeats}] {env_id} {method}: one process {single[c][-1]:.0f}, "
                    f"{args.cores} at once {bound[c][-1]:.0f}, training "
                    + ", ".join(f"{n} envs {r} {v} {trained[(*c, n, r, v)][-1]:.0f}" for n, r, v in variants)
                    + " steps/s",
                    flush=True,
                )
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    med = statistics.median
    rows = []
    for env_id, method in configs:
        c = (env_id, method)
        for n, r, v in variants:
            t = trained[(*c, n, r, v)]
            ratio = med(ratios[(*c, n, r, v)])
            verdict = "meets" if ratio >= GOAL[method] else "misses"
            rows.append(
                f"| {env_id} | {method} | {n} | {_rollout_label(env_id, n, args.rollout_size)} | {r} | {v} "
                f"| {med(single[c]):.0f} | {med(bound[c]):.0f} "
                f"({min(bound[c]):.0f}-{max(bound[c]):.0f}) | {med(bound[c]) / med(single[c]):.2f} "
                f"| {med(t):.0f} ({min(t):.0f}-{max(t):.0f}) | **{ratio:.2f}** "
                f"({min(ratios[(*c, n, r, v)]):.2f}-{max(ratios[(*c, n, r, v)]):.2f}) "
                f"| >= {GOAL[method]} ({verdict}) |"
            )
    from jedp.runs.machine import machine_info, machine_line

    lines = [
        "# Training throughput against the physics bound",
        "",
        f"Machine: {machine_line(machine_info())} ({platform.platform()}, Python {platform.python_version()}, "
        f"MuJoCo {mujoco.__version__}); {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}. Training: `jedp train` "
        "with hyperparameters jedp/data/ppo.yml (10 epochs, batch 256; n_steps "
        + (f"{args.rollout_size} / envs per env" if args.rollout_size else f"{_n_steps(args.envs[0])} per env")
        + f"), {args.steps} steps for PPO-RL and {max(2048, args.steps // 3)} for JEDP-RL. "
        f"Bound: {args.cores} single-env processes stepping random actions for {args.seconds:g} s at the same "
        f"time. {args.repeats} interleaved repeats; load average at start {load_start[0]:.2f}; wall time "
        f"{(time.time() - t_start) / 60:.1f} min.",
        f"Command: `python benchmarks/train_throughput.py{_cli_suffix(ap, args)}`",
        "",
        "| env | method | envs | steps per update | rollout | vec env | one process [steps/s] "
        f"| bound: {args.cores} processes at once [steps/s] | bound / one | training [steps/s] "
        "| training / bound | goal |",
        "|---|---|---:|---:|---|---|---:|---:|---:|---:|---:|---|",
        *rows,
        "",
        "Medians over the repeats (ranges in brackets). The bound is measured before the first training of each",
        "env and method and after every training; each training's ratio is against the mean of the bounds just",
        "before and just after it (this host's speed drifts within minutes), and the table shows their median.",
        "JEDP-RL's steps are RL steps, each with 5 probes and a",
        "return move of 20 ms (36 MuJoCo steps instead of 12). Rollout `lockstep` is SB3's (the policy acts on",
        "all envs, then all step); `async` runs one policy-and-step loop per env, with the observation",
        "statistics frozen within a rollout (`jedp.train.async_rollouts`): in a thread with vec env `thread`, in",
        "the env's worker process on a copy of the policy with `subproc` (actor processes; same results).",
    ]
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


def _n_steps(env_id: str) -> int:
    """ppo.yml's rollout steps per env for ``env_id``."""
    from jedp.train.hyperparams import load_hyperparams

    return int(load_hyperparams(env_id)["ppo"]["n_steps"])


def _rollout_label(env_id: str, n_envs: int, rollout_size: int | None) -> str:
    per_env = rollout_size // n_envs if rollout_size else _n_steps(env_id)
    return f"{per_env * n_envs} ({n_envs} x {per_env})"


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
