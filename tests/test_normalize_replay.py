"""The vectorized VecNormalize replay of an asynchronous rollout equals VecNormalize stepping, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecEnv, VecNormalize

from jedp.train.normalize_replay import NormalizeReplay


class _Scripted(VecEnv):
    """A vector env that returns given observations, rewards and dones, step after step."""

    def __init__(self, obs: np.ndarray, rewards: np.ndarray, dones: np.ndarray) -> None:
        box = spaces.Box(-np.inf, np.inf, obs.shape[2:], np.float32)
        super().__init__(obs.shape[1], box, spaces.Box(-1, 1, (2,), np.float32))
        self.obs, self.rewards, self.dones, self.t = obs, rewards, dones, 0

    def reset(self):
        return self.obs[0] * 0.5

    def step_async(self, actions) -> None:
        pass

    def step_wait(self):
        t, self.t = self.t, self.t + 1
        infos = [{"terminal_observation": self.obs[t, i] + 1.0} if d else {} for i, d in enumerate(self.dones[t])]
        return self.obs[t], self.rewards[t], self.dones[t], infos

    def close(self) -> None:
        pass

    def get_attr(self, attr_name, indices=None):
        return [None] * self.num_envs

    def set_attr(self, attr_name, value, indices=None) -> None:
        pass

    def env_method(self, method_name, *args, indices=None, **kwargs):
        return [None] * self.num_envs

    def env_is_wrapped(self, wrapper_class, indices=None):
        return [False] * self.num_envs


def _warmed(obs, rewards, dones, **kwargs) -> VecNormalize:
    """A VecNormalize whose statistics have seen a few scripted steps already (not the initial ones)."""
    norm = VecNormalize(_Scripted(obs, rewards, dones), gamma=0.97, **kwargs)
    norm.reset()
    for _ in range(5):
        norm.step(np.zeros((norm.num_envs, 2), np.float32))
    return norm


@pytest.mark.parametrize("n_envs", [1, 2, 3])
@pytest.mark.parametrize(
    "kwargs",
    [{}, {"norm_obs": False}, {"norm_reward": False}, {"training": False}, {"clip_obs": 0.5, "clip_reward": 0.3}],
)
def test_the_replay_equals_vecnormalize_stepping_bit_for_bit(n_envs, kwargs):
    rng = np.random.default_rng(n_envs)
    n, warm = 40, 5
    obs = rng.normal(2.0, 3.0, (n + warm, n_envs, 4)).astype(np.float32)
    rewards = rng.normal(-1.0, 2.0, (n + warm, n_envs)).astype(np.float32)
    dones = rng.random((n + warm, n_envs)) < 0.15
    training = kwargs.pop("training", True)
    stepped, replayed = (_warmed(obs, rewards, dones, **kwargs) for _ in range(2))
    stepped.training = replayed.training = training

    replay = NormalizeReplay(replayed, obs[warm:], rewards[warm:], dones[warm:])
    for t in range(n):
        new_obs, new_rewards, _, infos = stepped.step(np.zeros((n_envs, 2), np.float32))
        replay_infos = _raw_infos(obs, dones, warm + t)
        replay.apply(t, replay_infos)
        np.testing.assert_array_equal(replay.obs[t], new_obs)
        np.testing.assert_array_equal(replay.rewards[t], new_rewards)
        assert replay.obs.dtype == new_obs.dtype and replay.rewards.dtype == new_rewards.dtype
        for a, b in zip(replay_infos, infos, strict=True):
            assert a.keys() == b.keys()
            if "terminal_observation" in a:
                np.testing.assert_array_equal(a["terminal_observation"], b["terminal_observation"])
        for rms in ("obs_rms", "ret_rms") if stepped.norm_obs else ("ret_rms",):
            mine, theirs = getattr(replayed, rms), getattr(stepped, rms)
            np.testing.assert_array_equal(mine.mean, theirs.mean)
            np.testing.assert_array_equal(mine.var, theirs.var)
            assert mine.count == theirs.count
        np.testing.assert_array_equal(replayed.returns, stepped.returns)
        np.testing.assert_array_equal(replayed.old_obs, stepped.old_obs)
        np.testing.assert_array_equal(replayed.old_reward, stepped.old_reward)


def _raw_infos(obs, dones, t) -> list[dict]:
    return [{"terminal_observation": obs[t, i] + 1.0} if d else {} for i, d in enumerate(dones[t])]


def test_dict_observation_statistics_are_refused():
    norm = _warmed(*_data(), norm_obs=True)
    norm.obs_rms = {"a": norm.obs_rms}
    with pytest.raises(ValueError, match="flat observations"):
        NormalizeReplay(norm, *[x[5:] for x in _data()])


def _data():
    rng = np.random.default_rng(0)
    return (
        rng.normal(size=(20, 2, 3)).astype(np.float32),
        rng.normal(size=(20, 2)).astype(np.float32),
        rng.random((20, 2)) < 0.2,
    )
