"""A control learner's observation: the plain one with JEDP-RL's input width filled by noise.

JEDP-RL adds 75 J values to PPO's 15 inputs. Whether a learner is hurt by the width of such an input, rather than
helped or hurt by what J says, is measured by giving PPO the same number of inputs that carry nothing: i.i.d.
standard-normal values, drawn afresh at every observation from a generator seeded by the reset's seed.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

#: Mixed into the noise generator's seed, so its stream is apart from the env's own.
_STREAM = 0x9A15


class NoiseInputs(gym.ObservationWrapper[np.ndarray, np.ndarray, np.ndarray]):
    """``[o_t, n_t]`` with ``n_t`` ``count`` i.i.d. N(0, 1) values (float32), new at every observation.

    ## Arguments
    | argument | default | meaning                                   |
    |----------|---------|-------------------------------------------|
    | ``env``  | -       | the env whose observation is extended      |
    | ``count``| 75      | how many noise inputs (JEDP-RL's 5 x 15 J) |
    """

    def __init__(self, env: gym.Env, count: int = 75) -> None:
        super().__init__(env)
        if not (isinstance(count, int) and count >= 1):
            raise ValueError(f"count must be an integer >= 1, got {count!r}")
        self.count = count
        base = env.observation_space
        self.observation_space = spaces.Box(
            np.concatenate([base.low, np.full(count, -np.inf, np.float32)]),
            np.concatenate([base.high, np.full(count, np.inf, np.float32)]),
            dtype=np.float32,
        )
        self._rng = np.random.default_rng([0, _STREAM])

    def reset(self, *, seed: int | None = None, options=None):
        if seed is not None:
            self._rng = np.random.default_rng([int(seed), _STREAM])
        return super().reset(seed=seed, options=options)

    def observation(self, observation: np.ndarray) -> np.ndarray:
        noise = self._rng.standard_normal(self.count).astype(np.float32)
        return np.concatenate([np.asarray(observation, np.float32), noise])
