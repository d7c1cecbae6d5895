"""VecNormalize's per-step bookkeeping for a whole rollout at once, with the same numbers bit for bit.

An asynchronous rollout (:mod:`jedp.train.async_rollouts`) steps its envs without ``VecNormalize`` and replays
what it would have done, step by step in lockstep order, afterwards. Done literally, that is ~100 us of numpy
per step (``RunningMeanStd.update`` takes a mean and a variance of a two-row batch twice per step), which is
time the envs wait for. :class:`NormalizeReplay` takes every step's batch moments in one vectorized reduction
(the same reduction, row for row, so the same bits), runs only the running merge step by step, and normalizes
all observations and rewards on whole arrays (element-wise, so the same bits). ``apply(t)`` then puts the
``VecNormalize`` into the state lockstep stepping would have left after step ``t``, so a callback that saves it
mid-rollout (a checkpoint) saves exactly what lockstep PPO would have saved.
"""

from __future__ import annotations

import numpy as np
from stable_baselines3.common.running_mean_std import RunningMeanStd
from stable_baselines3.common.vec_env import VecNormalize

__all__ = ["NormalizeReplay"]


class NormalizeReplay:
    """``VecNormalize.step_wait``'s statistics, normalized observations and rewards for ``n`` steps of
    ``n_envs`` envs: ``raw_obs`` (n, n_envs, *obs_shape), ``rewards`` (n, n_envs) raw, ``dones`` (n, n_envs)."""

    def __init__(self, norm: VecNormalize, raw_obs: np.ndarray, rewards: np.ndarray, dones: np.ndarray) -> None:
        if norm.norm_obs and isinstance(norm.obs_rms, dict):
            raise ValueError("asynchronous rollouts support flat observations, not dict observation statistics")
        self.norm, self.raw_obs, self.raw_rewards, self.dones = norm, raw_obs, rewards, dones
        n = len(raw_obs)
        update_obs = norm.training and norm.norm_obs
        self.obs_states = _running(norm.obs_rms, raw_obs, n) if update_obs else None
        self.returns, self.ret_states = self._returns(n) if norm.training else (None, None)
        if norm.norm_obs:
            mean, var = _stacked(self.obs_states, norm.obs_rms, n)
            shape = (n, 1, *raw_obs.shape[2:])  # each step's statistics, broadcast over its envs
            # VecNormalize._normalize_obs then .astype(np.float32), element-wise on every step at once.
            scale = np.sqrt(var.reshape(shape) + norm.epsilon)
            self.obs = np.clip((raw_obs - mean.reshape(shape)) / scale, -norm.clip_obs, norm.clip_obs).astype(
                np.float32
            )
        else:
            self.obs = raw_obs.copy()
        if norm.norm_reward:
            _, ret_var = _stacked(self.ret_states, norm.ret_rms, n)
            scaled = rewards / np.sqrt(ret_var[:, None] + norm.epsilon)
            self.rewards = np.clip(scaled, -norm.clip_reward, norm.clip_reward).astype(np.float32)
        else:
            self.rewards = rewards.astype(np.float32)

    def _returns(self, n: int) -> tuple[np.ndarray, list]:
        """``_update_reward`` then ``returns[dones] = 0`` each step: the discounted returns each step's update
        sees, and the return statistics after each step."""
        norm, ret, seen = self.norm, self.norm.returns, []
        for t in range(n):
            ret = ret * norm.gamma + self.raw_rewards[t]
            seen.append(ret)
            ret = ret.copy()
            ret[self.dones[t]] = 0
        seen = np.stack(seen)
        return seen, _running(norm.ret_rms, seen, n)

    def apply(self, t: int, infos: list[dict]) -> None:
        """Leave the VecNormalize as lockstep stepping would after step ``t``, and normalize the terminal
        observations in that step's ``infos`` with the statistics of then."""
        norm = self.norm
        norm.old_obs, norm.old_reward = self.raw_obs[t], self.raw_rewards[t]
        if self.obs_states is not None:
            _restore(norm.obs_rms, self.obs_states[t])
        if self.ret_states is not None:
            _restore(norm.ret_rms, self.ret_states[t])
            norm.returns = self.returns[t].copy()
        for idx in np.flatnonzero(self.dones[t]):
            infos[idx]["terminal_observation"] = norm.normalize_obs(infos[idx]["terminal_observation"])
        norm.returns[self.dones[t]] = 0


def _running(rms: RunningMeanStd, batches: np.ndarray, n: int) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """The (mean, var, count) of ``rms`` after each of ``n`` ``update(batches[t])`` calls, ``rms`` unchanged.

    ``RunningMeanStd.update`` reduces a (n_envs, ...) batch over its first axis; the same reduction over the
    second axis of the stacked (n, n_envs, ...) batches runs the same additions in the same order per step."""
    means, variances = np.mean(batches, axis=1), np.var(batches, axis=1)
    scratch, states = rms.copy(), []
    for t in range(n):
        scratch.update_from_moments(means[t], variances[t], batches.shape[1])
        states.append((scratch.mean, scratch.var, scratch.count))
    return states


def _stacked(states: list | None, rms: RunningMeanStd, n: int) -> tuple[np.ndarray, np.ndarray]:
    """The mean and variance in force after each step: the running states, or ``rms``'s own when not updating."""
    if states is None:
        return np.stack([rms.mean] * n), np.stack([rms.var] * n)
    return np.stack([s[0] for s in states]), np.stack([s[1] for s in states])


def _restore(rms: RunningMeanStd, state: tuple[np.ndarray, np.ndarray, float]) -> None:
    rms.mean, rms.var, rms.count = state[0].copy(), state[1].copy(), state[2]
