"""A vectorized env that steps its environments in parallel threads of the training process.

The physics runs each control period as one ``mujoco.rollout`` call, which releases the GIL, and most of
an RL step is spent inside it, so threads run the environments' physics in parallel on all cores just as
SB3's ``SubprocVecEnv`` does, but without pipes, pickling or worker processes: observations and infos never
leave the process. On the 2-core development VM (MuJoCo 4.2) lockstep training on threads reaches 0.54 (PPO-RL)
and 0.72 (JEDP-RL) of the two-process bound on Stomach-v1 against 0.50 and 0.59 on ``SubprocVecEnv32``
workers, with the same results (``benchmarks/results/train_throughput.md``).

The threads take the envs from one queue per step, so with more envs than threads no thread idles behind a
fixed share while another still has a slow (contact-rich) step to run.

Each environment owns its own ``MjModel``/``MjData`` and is only ever touched by one thread at a time,
so the results are identical to ``DummyVecEnv``'s for the same seeds (a test checks it).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv
from stable_baselines3.common.vec_env.base_vec_env import VecEnvStepReturn


class ThreadVecEnv(DummyVecEnv):
    """``DummyVecEnv`` whose ``step_wait`` runs the environments' steps on a thread pool.

    :param env_fns: functions that each create a new environment.
    :param n_threads: worker threads (default: one per env, at most the CPU count).
    """

    def __init__(self, env_fns: list[Callable[[], gym.Env]], n_threads: int | None = None) -> None:
        super().__init__(env_fns)
        n = n_threads or min(self.num_envs, os.cpu_count() or 1)
        if n < 1:
            raise ValueError(f"n_threads must be >= 1, got {n}")
        self.n_threads = n
        # The calling thread steps envs too (one hand-off fewer per step).
        self._pool = ThreadPoolExecutor(max_workers=max(1, n - 1), thread_name_prefix="jedp-env")

    def _step_one(self, env_idx: int) -> None:
        obs, reward, done, info, reset_info = step_and_reset(self.envs[env_idx], self.actions[env_idx])
        self.buf_rews[env_idx] = reward
        self.buf_dones[env_idx] = done
        if reset_info is not None:
            self.reset_infos[env_idx] = reset_info
        self.buf_infos[env_idx] = info
        self._save_obs(env_idx, obs)

    def _step_queued(self, queue: Iterator[int]) -> None:
        # Each thread takes the next env that nobody has taken (``next`` on an iterator is atomic under
        # the GIL): with more envs than threads, a thread that drew a cheap step (no contact) goes on to
        # the next env instead of idling behind a fixed share.
        for i in queue:
            self._step_one(i)

    def step_wait(self) -> VecEnvStepReturn:
        queue = iter(range(self.num_envs))
        futures = [self._pool.submit(self._step_queued, queue) for _ in range(self.n_threads - 1)]
        try:
            self._step_queued(queue)
        finally:
            # Never leave a thread stepping when this returns or raises; result() re-raises what a
            # delegated step raised (e.g. an invalid action).
            for f in futures:
                f.result()
        # Every env.step returns a fresh info dict, so a shallow list copy is as safe as DummyVecEnv's
        # deepcopy and much cheaper.
        return self._obs_from_buf(), np.copy(self.buf_rews), np.copy(self.buf_dones), list(self.buf_infos)

    def close(self) -> None:
        self._pool.shutdown(wait=True)
        super().close()


def step_and_reset(env: gym.Env, action) -> tuple[Any, float, bool, dict, dict | None]:
    """One step with SB3's vector-env conventions: ``(obs, reward, done, info, reset_info)``.

    At an episode's end the env is reset and ``obs`` is the new episode's first observation; ``info`` holds
    the last one (``terminal_observation``) and ``TimeLimit.truncated``; ``reset_info`` is None otherwise.
    """
    obs, reward, terminated, truncated, info = env.step(action)
    done = terminated or truncated
    info["TimeLimit.truncated"] = truncated and not terminated
    reset_info = None
    if done:
        info["terminal_observation"] = obs
        obs, reset_info = env.reset()
    return obs, reward, done, info, reset_info


class SubprocVecEnv32(SubprocVecEnv):
    """SB3's ``SubprocVecEnv`` (one worker process per env) returning rewards as ``float32``, as ``DummyVecEnv``
    and ``ThreadVecEnv`` do: ``VecNormalize``'s running return then adds in the same precision, so a lockstep
    training on subprocess workers is the threaded one bit for bit (a test), only without sharing one GIL."""

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, dones, infos = super().step_wait()
        return obs, rewards.astype(np.float32), dones, infos
