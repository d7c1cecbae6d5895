"""The controller interface and registry: non-learning policies, evaluable like a trained policy."""

from __future__ import annotations

from collections.abc import Callable

import gymnasium as gym
import numpy as np


class Controller:
    """A non-learning policy bound to one env: ``reset()`` at each episode start, then ``action = c(obs)``.

    Episode runners (``jedp.evaluate.rollout``) call ``reset`` after every ``env.reset``, so a controller
    may keep per-episode state (a Jacobian estimated at the start pose, a Broyden estimate, ...).
    """

    name: str = ""
    step_cost: float = 1.0
    """MuJoCo steps per RL step relative to a plain env step (as ``Method.step_cost``): scheduling weight only."""

    def __init__(self, env: gym.Env) -> None:
        self.env = env
        self.base = env.unwrapped

    def reset(self) -> None:
        """A new episode has started (the env has just been reset)."""

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        raise NotImplementedError


CONTROLLERS: dict[str, type[Controller]] = {}


def register_controller(name: str) -> Callable[[type[Controller]], type[Controller]]:
    """Class decorator: register a ``Controller`` subclass under ``name`` (``jedp evaluate --controller``)."""

    def add(cls: type[Controller]) -> type[Controller]:
        if name in CONTROLLERS:
            raise ValueError(f"controller {name!r} is already registered")
        cls.name = name
        CONTROLLERS[name] = cls
        return cls

    return add


def make_controller(name: str, env: gym.Env, **kwargs) -> Controller:
    try:
        cls = CONTROLLERS[name]
    except KeyError:
        raise ValueError(f"unknown controller {name!r}; registered: {', '.join(CONTROLLERS)}") from None
    return cls(env, **kwargs)
