"""How much would asynchronous rollouts gain over SB3's lockstep ones? Env + policy loops without PPO's update.

Issue 12 asks PPO-RL training for >= 0.6 of the two-core physics bound. Inside training, ~80 % of the time is
the vector env's ``step_wait``. This benchmark separates what the lockstep costs from what the GIL costs, with
the paper's policy (MLP 256-128-64-32, tanh, one torch thread) acting on random-initialised weights:

- ``bound``: two single-env processes stepping random actions at the same time (``train_throughput.py``'s bound);
- ``free threads``: one thread per env, random actions, no vector env and no policy (the thread ceiling: the
  envs only share the GIL);
- ``free threads + policy``: the same, each thread running the policy (batch 1) on its own env's observation
  before each step: a fully asynchronous rollout with no hand-off;
- ``async``: worker threads step the envs, and the main thread runs the policy on each env as soon as its step
  returns (EnvPool's async mode, batch 1);
- ``lockstep``: ``ThreadVecEnv`` with the policy batched over all envs between vector steps (what PPO's
  ``collect_rollouts`` does); also with twice as many envs as threads;
- ``processes + policy``: one process per core, each with its own copy of the policy acting on its own envs
  (batched over them) before stepping them in turn: actor processes, which share no GIL.

Every mode runs ``--seconds`` per repeat, interleaved, and the table gives medians and each mode's median ratio
to the bound of its own repeat. Run: ``python benchmarks/rollout_overlap.py`` on an idle machine.
"""

from __future__ import annotations

import argparse
import os
import platform
import queue
import statistics
import sys
import threading
import time
from pathlib import Path

import gymnasium as gym
import mujoco
import numpy as np
import torch as th

sys.path.insert(0, str(Path(__file__).resolve().parent))
import jedp  # noqa: F401  (registers the envs)
from jedp.train.thread_vec_env import ThreadVecEnv
from train_throughput import env_rate, summed_rate


def make_policy(env_id: str):
    from stable_baselines3 import PPO
    from torch import nn

    th.set_num_threads(1)
    th.distributions.Distribution.set_default_validate_args(False)
    kwargs = {"net_arch": {"pi": [256, 128, 64, 32], "vf": [256, 128, 64, 32]}, "activation_fn": nn.Tanh}
    policy = PPO("MlpPolicy", gym.make(env_id), policy_kwargs=kwargs, device="cpu", seed=0).policy

    def act(obs: np.ndarray) -> np.ndarray:
        with th.no_grad():
            actions, _, _ = policy(th.as_tensor(obs, dtype=th.float32))
        return np.clip(actions.numpy(), -1.0, 1.0)

    return act


def free_threads(env_id: str, n: int, seconds: float, act=None) -> float:
    envs = [gym.make(env_id) for _ in range(n)]
    rates = [0.0] * n
    barrier = threading.Barrier(n)

    def run(i: int) -> None:
        env, rng = envs[i], np.random.default_rng(i)
        obs, _ = env.reset(seed=100 + i)
        barrier.wait()
        k, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            a = act(obs[None])[0] if act else rng.uniform(-1, 1, 5).astype(np.float32)
            obs, _, term, trunc, _ = env.step(a)
            k += 1
            if term or trunc:
                obs, _ = env.reset()
        rates[i] = k / (time.perf_counter() - t0)

    threads = [threading.Thread(target=run, args=(i,)) for i in range(n)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    return sum(rates)


def async_main_policy(env_id: str, n: int, workers: int, seconds: float, act) -> float:
    envs = [gym.make(env_id) for _ in range(n)]
    todo: queue.SimpleQueue = queue.SimpleQueue()
    done: queue.SimpleQueue = queue.SimpleQueue()

    def worker() -> None:
        while (item := todo.get()) is not None:
            i, a = item
            obs, _, term, trunc, _ = envs[i].step(a)
            if term or trunc:
                obs, _ = envs[i].reset()
            done.put((i, obs))

    threads = [threading.Thread(target=worker) for _ in range(workers)]
    for t in threads:
        t.start()
    for i, env in enumerate(envs):
        todo.put((i, act(env.reset(seed=100 + i)[0][None])[0]))
    k, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        i, obs = done.get()
        k += 1
        todo.put((i, act(obs[None])[0]))
    rate = k / (time.perf_counter() - t0)
    for _ in range(n):
        done.get()
    for _ in threads:
        todo.put(None)
    for t in threads:
        t.join()
    return rate


def lockstep(env_id: str, n: int, seconds: float, act) -> float:
    venv = ThreadVecEnv([lambda: gym.make(env_id)] * n, n_threads=min(n, os.cpu_count() or 1))
    venv.seed(100)
    obs = venv.reset()
    k, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        obs, *_ = venv.step(act(obs))
        k += n
    rate = k / (time.perf_counter() - t0)
    venv.close()
    return rate


def _actor_process(env_id: str, n_envs: int, seconds: float, seed: int, barrier, out) -> None:
    """One actor: its own policy, ``n_envs`` envs stepped in turn after one batched forward pass."""
    act = make_policy(env_id)
    envs = [gym.make(env_id) for _ in range(n_envs)]
    obs = np.stack([env.reset(seed=seed + i)[0] for i, env in enumerate(envs)])
    barrier.wait()
    k, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        actions = act(obs)
        for i, env in enumerate(envs):
            o, _, term, trunc, _ = env.step(actions[i])
            obs[i] = env.reset()[0] if term or trunc else o
        k += n_envs
    out.put(k / (time.perf_counter() - t0))


def actor_processes(env_id: str, processes: int, n_envs: int, seconds: float) -> float:
    """Summed env steps/s of ``processes`` actor processes at once."""
    return summed_rate(_actor_process, [(env_id, n_envs, seconds, 100 + 10 * i) for i in range(processes)])


def main() -> None:
    cores = os.cpu_count() or 1
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--env", default="JEDP/Stomach-v1")
    ap.add_argument("--seconds", type=float, default=6.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", default="benchmarks/results/rollout_overlap.md")
    args = ap.parse_args()
    act = make_policy(args.env)
    n = cores
    modes = {
        "bound: 2 processes, random actions": lambda: env_rate(args.env, "ppo", n, args.seconds),
        "free threads, random actions": lambda: free_threads(args.env, n, args.seconds),
        "free threads + policy (batch 1)": lambda: free_threads(args.env, n, args.seconds, act),
        f"async: {n} worker threads, policy on the main thread": lambda: async_main_policy(
            args.env, n, n, args.seconds, act
        ),
        f"lockstep: ThreadVecEnv {n} envs + batched policy": lambda: lockstep(args.env, n, args.seconds, act),
        f"lockstep: ThreadVecEnv {2 * n} envs + batched policy": lambda: lockstep(args.env, 2 * n, args.seconds, act),
        f"processes: {n} actors, 1 env + policy each": lambda: actor_processes(args.env, n, 1, args.seconds),
        f"processes: {n} actors, 2 envs + batched policy each": lambda: actor_processes(args.env, n, 2, args.seconds),
    }
    load = os.getloadavg()[0]
    t_start = time.time()
    rates: dict[str, list[float]] = {m: [] for m in modes}
    ratios: dict[str, list[float]] = {m: [] for m in modes}
    for rep in range(args.repeats):
        row = {m: f() for m, f in modes.items()}
        bound = row[next(iter(modes))]
        for m, r in row.items():
            rates[m].append(r)
            ratios[m].append(r / bound)
        print(f"repeat {rep + 1}: " + ", ".join(f"{r:.0f}" for r in row.values()), flush=True)
    lines = [
        "# Rollout overlap: lockstep against asynchronous env stepping (no PPO update)",
        "",
        f"Machine: {platform.platform()}, {cores} CPUs, Python {platform.python_version()}, MuJoCo "
        f"{mujoco.__version__}; {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}. {args.env}, "
        f"{args.seconds:.0f} s per mode, {args.repeats} interleaved repeats; load average at start {load:.2f}; "
        f"wall time {(time.time() - t_start) / 60:.1f} min.",
        f"Command: `python benchmarks/rollout_overlap.py --env {args.env} --seconds {args.seconds} "
        f"--repeats {args.repeats}" + (f" --out {args.out}" if args.out != ap.get_default("out") else "") + "`",
        "",
        "| mode | env steps/s (median, range) | / bound of the same repeat (median, range) |",
        "|---|---:|---:|",
    ]
    for m in modes:
        r, q = rates[m], ratios[m]
        lines.append(
            f"| {m} | {statistics.median(r):.0f} ({min(r):.0f}-{max(r):.0f}) "
            f"| {statistics.median(q):.2f} ({min(q):.2f}-{max(q):.2f}) |"
        )
    Path(args.out).write_text("\n".join(lines) + "\n")
    print(Path(args.out).read_text())


if __name__ == "__main__":
    main()
