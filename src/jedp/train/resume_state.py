"""Exact resume: the part of a PPO run's future that ``model.zip`` and ``vecnormalize.pkl`` do not hold.

A checkpoint is taken between two rollouts, after PPO's update. Besides the policy, its optimizer and the
observation statistics, what decides the rest of the run is:

- every environment in the middle of its episode: the physics, the env's RNG, the episode's step count
  and the Monitor's running return (each env stack is pickled whole, through :class:`SnapshotEnv`);
- PPO's last observation and episode-start flags, and VecNormalize's running discounted returns;
- for a recurrent policy (sb3-contrib's RecurrentPPO), the actor's and critic's LSTM states after the last
  step (``_last_lstm_states``, which ``model.zip`` leaves out: a loaded model starts from zeros);
- the global RNGs (torch samples the actions, numpy shuffles the minibatches), and with asynchronous rollouts
  each env's action generator.

With all of it restored, a killed and resumed training equals an uninterrupted one bit for bit (a test
checks it). ``state.json`` says whether a checkpoint is exact; older checkpoints without this file
resume with freshly reset envs.
"""

from __future__ import annotations

import pickle
import random
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from jedp.runs.folder import one_line

RESUME_FILE = "resume.pkl"


class SnapshotEnv(gym.Wrapper):
    """Outermost training wrapper that can hand out and take back its whole env stack as bytes.

    ``VecEnv.env_method`` reaches it in every vectorized env kind, subprocess workers included.
    """

    def get_resume_blob(self) -> bytes:
        return pickle.dumps(self.env)

    def set_resume_blob(self, blob: bytes) -> None:
        self.env = pickle.loads(blob)

    def apply(self, fn: Callable[..., Any], *args: Any) -> Any:
        """``fn(self, *args)`` where the env lives: through ``VecEnv.env_method`` this runs code next to the env in
        a subprocess worker (an asynchronous rollout's actor process, ``jedp.train.async_rollouts``)."""
        return fn(self, *args)


def capture(model) -> dict[str, Any]:
    """Everything beyond the saved model and normalization that the next rollout depends on."""
    import torch

    norm = model.get_vec_normalize_env()
    return {
        "envs": model.get_env().env_method("get_resume_blob"),
        "last_obs": model._last_obs,
        "last_episode_starts": model._last_episode_starts,
        "last_original_obs": model._last_original_obs,
        "norm_returns": None if norm is None else norm.returns.copy(),
        "last_lstm_states": _lstm_states(model),
        # Asynchronous rollouts sample each env's actions from its own generator (jedp.train.async_rollouts).
        "rollout_generators": (
            model.rollout_generator_states() if hasattr(model, "rollout_generator_states") else None
        ),
        "rng": {"torch": torch.get_rng_state(), "numpy": np.random.get_state(), "python": random.getstate()},
    }


def _lstm_states(model):
    """RecurrentPPO's ``_last_lstm_states`` (an ``RNNStates`` of torch tensors), or None for other models."""
    states = getattr(model, "_last_lstm_states", None)
    if states is None:
        return None
    pi, vf = states
    return type(states)(tuple(t.detach().clone() for t in pi), tuple(t.detach().clone() for t in vf))


def _restore_lstm_states(model, states, path: Path) -> None:
    if states is None:
        return
    current = getattr(model, "_last_lstm_states", None)
    if current is None:
        raise ValueError(f"{path} holds LSTM states but the model ({type(model).__name__}) has none")
    want = tuple(current.pi[0].shape)
    if tuple(states.pi[0].shape) != want:
        raise ValueError(f"{path} holds LSTM states of shape {tuple(states.pi[0].shape)}, the model needs {want}")
    device = current.pi[0].device
    pi, vf = states
    model._last_lstm_states = type(current)(tuple(t.to(device) for t in pi), tuple(t.to(device) for t in vf))


def save(model, path: Path) -> None:
    with Path(path).open("wb") as fh:
        pickle.dump(capture(model), fh, protocol=pickle.HIGHEST_PROTOCOL)


def restore(model, path: Path) -> bool:
    """Put the envs, PPO's last observation (and LSTM states) and the RNGs back as they were; False if ``path``
    is absent.

    Call it after ``PPO.load`` (which consumes random numbers and discards the last observation).
    """
    import torch

    path = Path(path)
    if not path.exists():
        return False
    try:
        with path.open("rb") as fh:
            state = pickle.load(fh)
    except Exception as exc:  # unpickling corrupt bytes can raise almost anything
        raise ValueError(f"{path}: truncated or corrupt resume state ({one_line(exc)})") from None
    venv = model.get_env()
    if len(state["envs"]) != venv.num_envs:
        raise ValueError(f"{path} holds {len(state['envs'])} envs but the run has {venv.num_envs}")
    for i, blob in enumerate(state["envs"]):
        venv.env_method("set_resume_blob", blob, indices=[i])
    model._last_obs = state["last_obs"]
    model._last_episode_starts = state["last_episode_starts"]
    model._last_original_obs = state["last_original_obs"]
    # .get: a checkpoint written before recurrent methods existed has no such entry (and needs none).
    _restore_lstm_states(model, state.get("last_lstm_states"), path)
    generators = state.get("rollout_generators")
    if generators is not None:
        if not hasattr(model, "set_rollout_generator_states"):
            raise ValueError(f"{path} was written with asynchronous rollouts; resume it with rollout 'async'")
        model.set_rollout_generator_states(generators)
    norm = model.get_vec_normalize_env()
    if norm is not None and state["norm_returns"] is not None:
        norm.returns = state["norm_returns"].copy()
    torch.set_rng_state(state["rng"]["torch"])
    np.random.set_state(state["rng"]["numpy"])
    random.setstate(state["rng"]["python"])
    return True
