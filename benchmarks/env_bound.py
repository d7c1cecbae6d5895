"""The env against its own physics bound, paired episode by episode (issue 30, item 2).

``env_throughput.py`` times the env and its replay bound as two runs seconds apart; on a shared VM their
ratio swings by +-10 % between runs. Here every episode is timed four ways back to back, on the same states:

* ``env``: ``gym.make(ENV)`` (wrappers included, as a learner sees it): ``reset(seed=e)`` and the episode's
  uniform random actions until it ends;
* ``no lazy close``: the same with ``EndoscopePhysics.lazy_closing_acceleration`` off (every period's closing
  forward pass runs its acceleration stage, contacts or not);
* ``neither``: also ``reuse_closing_forward`` off, so every period starts with a full ``mj_step`` and ends with
  a full ``mj_forward`` (the physics calls before these two savings);
* ``bound``: the episode's control periods replayed as bare ``mj_step`` calls, each period from its own start
  state and warm start with its own per-substep controls set by ``mj_setState``
  (``env_throughput.replay_seconds``): exactly the physics the env ran, no env code.

The env is deterministic, so all of them see the same trajectory; the script checks that the env variants
produce the same observations bit for bit. Per episode, ``env / bound`` is the bound's time over the env's
(1 = no overhead); the table gives the median over episodes and repeats and the ratio of summed times.

Run: ``PYTHONPATH=src python benchmarks/env_bound.py`` on an idle machine (about 2 min).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import hashlib  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

import jedp  # noqa: E402, F401  (registers the envs)
from env_throughput import PeriodRecorder, machine_description, replay_seconds  # noqa: E402  (benchmarks/ is on the path)
from jedp.sim.physics import EndoscopePhysics  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results" / "env_bound.md"
#: variant -> (reuse_closing_forward, lazy_closing_acceleration)
VARIANTS = {"env": (True, True), "no lazy close": (True, False), "neither": (False, False)}


def episode_actions(seed: int, n: int) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-1.0, 1.0, (n, 5)).astype(np.float32)


def run_episode(env: gym.Env, seed: int, actions: np.ndarray) -> tuple[float, int, str]:
    """Reset with ``seed`` and step ``actions`` until the episode ends: (seconds, steps, digest of observations)."""
    digest = hashlib.sha256()
    clock = time.perf_counter
    t = clock()
    obs, _ = env.reset(seed=seed)
    steps = 0
    for a in actions:
        obs, _, terminated, truncated, _ = env.step(a)
        steps += 1
        digest.update(obs.tobytes())
        if terminated or truncated:
            break
    return clock() - t, steps, digest.hexdigest()


def measure(env_id: str, episodes: int, repeats: int, max_steps: int) -> dict:
    env = gym.make(env_id)
    seeds = list(range(episodes))
    actions = {s: episode_actions(1000 + s, max_steps) for s in seeds}
    periods, steps = {}, {}
    for s in seeds:  # untimed pass: the periods each episode runs
        with PeriodRecorder() as rec:
            _, steps[s], _ = run_episode(env, s, actions[s])
        periods[s] = rec.periods
    ratios = {v: [] for v in VARIANTS}
    totals = {v: 0.0 for v in (*VARIANTS, "bound")}
    digests: dict[tuple[str, int], str] = {}
    for rep in range(repeats):
        for s in seeds:
            order = list(VARIANTS) if (rep + s) % 2 == 0 else list(VARIANTS)[::-1]  # alternate who goes first
            times = {}
            for v in order:
                EndoscopePhysics.reuse_closing_forward, EndoscopePhysics.lazy_closing_acceleration = VARIANTS[v]
                times[v], n, digest = run_episode(env, s, actions[s])
                if n != steps[s] or digests.setdefault((v, s), digest) != digest:
                    raise RuntimeError(f"{env_id} episode {s}: {v} is not deterministic")
            EndoscopePhysics.reuse_closing_forward = EndoscopePhysics.lazy_closing_acceleration = True
            times["bound"] = replay_seconds(periods[s])[0]
            for v in VARIANTS:
                ratios[v].append(times["bound"] / times[v])
            for v, t in times.items():
                totals[v] += t
    env.close()
    same = all(digests[("env", s)] == digests[(v, s)] for s in seeds for v in VARIANTS)
    n_steps = repeats * sum(steps.values())
    return {
        "env_id": env_id,
        "episodes": episodes,
        "steps": sum(steps.values()),
        "substeps": len(periods[seeds[0]][0][3]),
        "median": {v: statistics.median(r) for v, r in ratios.items()},
        "quartiles": {v: [float(np.percentile(r, q)) for q in (25, 50, 75)] for v, r in ratios.items()},
        "summed": {v: totals["bound"] / totals[v] for v in VARIANTS},
        "ms_per_step": {v: 1e3 * t / n_steps for v, t in totals.items()},
        "same_observations": same,
    }


def render(machine: dict[str, str], results: list[dict], args, elapsed: float) -> str:
    lines = [
        "# The env against its physics bound, paired per episode",
        "",
        f"`python benchmarks/env_bound.py {' '.join(sys.argv[1:])}` "
        f"({time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}): each episode "
        "(reset with seed e, uniform random actions until it ends) timed through `gym.make` as it is (`env`), "
        "with one or both of the forward-pass savings off, and as its periods' bare `mj_step` replay "
        "(`bound`), back to back on the same states.",
        "",
        "| | |",
        "|---|---|",
        *(f"| {k} | {v} |" for k, v in machine.items()),
        f"| wall time | {elapsed:.0f} s |",
        "",
        "| env | episodes x repeats | RL steps | substeps / RL step | ms / RL step: "
        + " | ".join(VARIANTS)
        + " | bound | env / bound: median [quartiles] | "
        + " | ".join(f"{v} / bound" for v in list(VARIANTS)[1:])
        + " | summed env / bound | same observations |",
        "|---|---:|---:|---:|" + "---:|" * (len(VARIANTS) + 1) + "---:|" * len(VARIANTS) + "---:|---|",
    ]
    for r in results:
        q = r["quartiles"]
        cells = [f"{r['ms_per_step'][v]:.3f}" for v in VARIANTS] + [f"{r['ms_per_step']['bound']:.3f}"]
        cells.append(f"**{r['median']['env']:.2f}** [{q['env'][0]:.2f}, {q['env'][2]:.2f}]")
        cells += [f"{r['median'][v]:.2f} [{q[v][0]:.2f}, {q[v][2]:.2f}]" for v in list(VARIANTS)[1:]]
        cells.append(f"{r['summed']['env']:.2f}")
        cells.append("yes" if r["same_observations"] else "**no**")
        lines.append(
            f"| {r['env_id']} | {r['episodes']} x {args.repeats} | {r['steps']} | {r['substeps']} | "
            + " | ".join(cells)
            + " |"
        )
    lines += [
        "",
        "* env / bound: the bound's time over the env's on the same episode (1 = no overhead); the env's time "
        "includes its reset and the wrappers, the bound has neither. Quartiles over episodes and repeats.",
        "* no lazy close: `EndoscopePhysics.lazy_closing_acceleration = False` (every closing forward runs its "
        "acceleration stage); neither: also `reuse_closing_forward = False` (every period starts with a full "
        "`mj_step`): the physics calls before these savings, with the rest of the code as it is now.",
        "* same observations: every variant's observation bytes agree on every episode.",
    ]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--envs", nargs="+", default=["JEDP/Stomach-v0", "JEDP/Stomach-v1"])
    ap.add_argument("--episodes", type=int, default=8)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--max-steps", type=int, default=1000, help="actions drawn per episode (it ends earlier)")
    ap.add_argument("--cpu", type=int, default=None, help="pin the process to this CPU (Linux)")
    ap.add_argument("--out", type=Path, default=RESULTS)
    args = ap.parse_args(argv)
    if args.cpu is not None and hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {args.cpu})
    warnings.filterwarnings("ignore", category=DeprecationWarning)
    machine = machine_description()
    t0 = time.perf_counter()
    results = []
    for env_id in args.envs:
        r = measure(env_id, args.episodes, args.repeats, args.max_steps)
        results.append(r)
        each = ", ".join(f"{v} {r['median'][v]:.2f}" for v in VARIANTS)
        print(f"{env_id}: median / bound: {each}; same observations {r['same_observations']}", flush=True)
    text = render(machine, results, args, time.perf_counter() - t0)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
