"""Where an asynchronous PPO-RL training's time goes: the workers' rollouts, the replay and PPO's update.

Two trainings of ``--steps`` on ``--env`` with ``--rollout async``, timed from outside SB3 (wrappers around the
methods, no profiler):

- 2 envs in actor processes (``--vec-env subproc``): seconds per rollout waiting for the workers, in the
  replay (reward normalization, callbacks, buffer) and in PPO's update;
- 1 env in a thread (``--vec-env dummy``): milliseconds per step in the policy's batch-1 step and in the env's
  step, and the share of steps in contact.

Run: ``python benchmarks/async_time_split.py`` on an idle machine.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import mujoco
from stable_baselines3 import PPO

from jedp.train import TrainConfig, train
from jedp.train import async_rollouts as ar


def _timed(store: list[float], fn):
    def wrapped(*args, **kwargs):
        t0 = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            store.append(time.perf_counter() - t0)

    return wrapped


def _train(env_id: str, steps: int, n_envs: int, vec_env: str) -> None:
    cfg = TrainConfig(
        method="ppo",
        env_id=env_id,
        steps=steps,
        n_envs=n_envs,
        vec_env=vec_env,
        rollout="async",
        out=tempfile.mkdtemp(prefix="jedp_split_"),
        checkpoint_every=10**9,
        checkpoint_every_s=1e9,
    )
    train(cfg, progress_bar=False, argv=["benchmark"])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env", default="JEDP/Stomach-v0")
    ap.add_argument("--steps", type=int, default=8192)
    ap.add_argument("--out", default="benchmarks/results/async_time_split.md")
    args = ap.parse_args()
    t: dict[str, list[float]] = defaultdict(list)
    originals = (ar.AsyncRolloutPPO._actor_process_loops, ar.AsyncRolloutPPO._replay, PPO.train)
    ar.AsyncRolloutPPO._actor_process_loops = _timed(t["workers"], originals[0])
    ar.AsyncRolloutPPO._replay = _timed(t["replay"], originals[1])
    PPO.train = _timed(t["update"], originals[2])
    _train(args.env, args.steps, 2, "subproc")
    ar.AsyncRolloutPPO._actor_process_loops, ar.AsyncRolloutPPO._replay, PPO.train = originals

    act, step, contact = [], [], [0]
    orig_act, orig_step = ar._EnvLoop._act, ar.step_and_reset

    def counted_step(env, action):
        out = _timed(step, orig_step)(env, action)
        contact[0] += int(out[0][14] > 0.5)  # the observation's contact flag
        return out

    ar._EnvLoop._act = _timed(act, orig_act)
    ar.step_and_reset = counted_step
    _train(args.env, args.steps // 2, 1, "dummy")
    ar._EnvLoop._act, ar.step_and_reset = orig_act, orig_step

    med = statistics.median
    lines = [
        "# Where an asynchronous PPO-RL training's time goes",
        "",
        f"Machine: {platform.platform()}, Python {platform.python_version()}, MuJoCo {mujoco.__version__}; "
        f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}. {args.env}, jedp/data/ppo.yml (n_steps 512 per env).",
        f"Command: `python benchmarks/async_time_split.py --env {args.env} --steps {args.steps}`",
        "",
        f"**2 envs in actor processes, {args.steps} steps**, seconds per rollout of 1024 steps (median over "
        f"{len(t['workers'])} rollouts):",
        "",
        "| workers' rollouts | replay | PPO update |",
        "|---:|---:|---:|",
        f"| {med(t['workers']):.3f} | {med(t['replay']):.3f} | {med(t['update']):.3f} |",
        "",
        f"**1 env in a thread, {args.steps // 2} steps**, ms per step (mean): policy step "
        f"{1e3 * sum(act) / len(act):.3f}, env step {1e3 * sum(step) / len(step):.3f}; "
        f"contact in {100 * contact[0] / len(step):.1f} % of the steps.",
    ]
    Path(args.out).write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
