"""``random``: uniform actions in the action box (the floor every method must beat)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from jedp.controllers.base import Controller, register_controller


@register_controller("random")
class RandomController(Controller):
    def __init__(self, env: gym.Env, seed: int = 0) -> None:
        super().__init__(env)
        self.space = env.action_space
        self.space.seed(seed)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return self.space.sample()
