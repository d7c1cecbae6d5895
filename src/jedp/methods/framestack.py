"""``StackedObservations``: the last k observations as one flat vector (the FrameStack-PPO baseline's input).

Gymnasium's ``FrameStackObservation`` gives a ``(k, d)`` observation, and its ``FlattenObservation`` holds a
lambda, which does not pickle: the exact-resume checkpoints pickle every training env stack whole
(``jedp.train.resume_state.SnapshotEnv``). This wrapper does both in one picklable step.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

#: Observations stacked by the FrameStack-PPO baseline.
FRAME_STACK = 4


class StackedObservations(gym.Wrapper[np.ndarray, np.ndarray, np.ndarray, np.ndarray], gym.utils.RecordConstructorArgs):
    """Observe ``[o_{t-k+1}, ..., o_t]`` flattened (oldest first); at reset every slot holds the first observation.

    :param env: an env with a 1-D ``Box`` observation of size d.
    :param k: observations stacked; the observation becomes ``k * d``-D.
    """

    def __init__(self, env: gym.Env, k: int = FRAME_STACK) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, k=k)
        gym.Wrapper.__init__(self, env)
        box = env.observation_space
        if not isinstance(box, spaces.Box) or len(box.shape) != 1:
            raise ValueError(f"StackedObservations needs a 1-D Box observation, got {box}")
        if int(k) < 1:
            raise ValueError(f"k must be >= 1, got {k}")
        self.k = int(k)
        self.observation_space = spaces.Box(np.tile(box.low, self.k), np.tile(box.high, self.k), dtype=box.dtype)
        self._frames = np.zeros((self.k, box.shape[0]), dtype=box.dtype)

    def _stacked(self) -> np.ndarray:
        return self._frames.reshape(-1).copy()

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        self._frames[:] = obs
        return self._stacked(), info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._frames[:-1] = self._frames[1:]
        self._frames[-1] = obs
        return self._stacked(), reward, terminated, truncated, info
