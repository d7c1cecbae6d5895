"""The method registry: the paper's PPO-RL and JEDP-RL, and the FrameStack-PPO and Recurrent-PPO baselines."""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym

from jedp.envs.layout import OBS_LAYOUT
from jedp.jacobian.wrapper import JacobianExploration, augmented_dim
from jedp.methods.framestack import FRAME_STACK, StackedObservations


@dataclass(frozen=True)
class Method:
    """One learned method of the study."""

    name: str
    """Registry key and ``--method`` value."""
    label: str
    """Name in tables and figure legends."""
    color: str
    """Matplotlib colour in figures."""
    wrap: Callable[[gym.Env, Mapping[str, Any]], gym.Env]
    """Wraps a base env for this method, given the run's method settings (``TrainConfig.jacobian``)."""
    observation_dim: Callable[[Mapping[str, Any]], int]
    """Size of the observation the policy sees, given the method settings."""
    observation_flags: Callable[[Mapping[str, Any]], str]
    """The CLI flags that decide the observation (named in compatibility errors)."""
    algorithm: str = "stable_baselines3.PPO"
    """Import path of the SB3 algorithm class."""
    settings_keys: tuple[str, ...] = field(default=())
    """Method settings that change the observation (compared when fine-tuning)."""
    in_default_study: bool = True
    """Whether ``jedp reproduce`` trains it without ``--methods`` (the paper's two methods; baselines opt in)."""
    policy: str | None = None
    """The algorithm's policy name (e.g. ``MlpLstmPolicy``); None: the hyperparameters' ``policy``."""
    policy_kwargs: tuple[tuple[str, Any], ...] = ()
    """Policy keyword arguments added to the hyperparameters' ``policy_kwargs`` (e.g. the LSTM's size)."""
    recurrent: bool = False
    """The policy carries a hidden state through an episode: ``predict`` takes ``state`` and ``episode_start``,
    and the exact-resume state holds the LSTM states."""

    def resolve_hyperparams(self, hp: Mapping[str, Any]) -> dict[str, Any]:
        """The shared hyperparameters (``jedp.train.hyperparams.load_hyperparams``) as this method trains with
        them: everything the algorithm accepts is kept; the policy name and extra policy arguments are its own."""
        out = dict(hp)
        if self.policy is not None:
            out["policy"] = self.policy
        if self.policy_kwargs:
            ppo = dict(out["ppo"])
            ppo["policy_kwargs"] = {**ppo.get("policy_kwargs", {}), **dict(self.policy_kwargs)}
            out["ppo"] = ppo
        return out

    def algorithm_class(self) -> type:
        module, name = self.algorithm.rsplit(".", 1)
        return getattr(importlib.import_module(module), name)

    def load(self, path, **kwargs):
        """The algorithm's ``load`` on CPU, with a one-line error for a truncated or corrupt file."""
        import zipfile

        try:
            return self.algorithm_class().load(path, device="cpu", **kwargs)
        except (zipfile.BadZipFile, EOFError, KeyError, RuntimeError) as exc:
            raise ValueError(f"{path} is truncated or corrupt ({type(exc).__name__}: {exc})") from None


METHODS: dict[str, Method] = {}


def register(method: Method) -> Method:
    if method.name in METHODS:
        raise ValueError(f"method {method.name!r} is already registered")
    METHODS[method.name] = method
    return method


def get_method(name: str) -> Method:
    try:
        return METHODS[name]
    except KeyError:
        raise ValueError(f"unknown method {name!r}; registered: {', '.join(METHODS)}") from None


def method_names() -> tuple[str, ...]:
    return tuple(METHODS)


def default_study_methods() -> tuple[str, ...]:
    """The methods ``jedp reproduce`` trains by default, in registration order."""
    return tuple(name for name, m in METHODS.items() if m.in_default_study)


def _jedp_wrap(env: gym.Env, settings: Mapping[str, Any]) -> gym.Env:
    return JacobianExploration(env, **settings)


register(
    Method(
        name="ppo",
        label="PPO-RL",
        color="tab:blue",
        wrap=lambda env, settings: env,
        observation_dim=lambda settings: OBS_LAYOUT.dim,
        observation_flags=lambda settings: "--method ppo",
    )
)
register(
    Method(
        name="jedp",
        label="JEDP-RL",
        color="tab:red",
        wrap=_jedp_wrap,
        observation_dim=lambda settings: augmented_dim(settings.get("features", "all")),
        observation_flags=lambda settings: f"--method jedp --features {settings.get('features', 'all')}",
        settings_keys=("features",),
    )
)


# ---------------------------------------------------------------------------------------------- baselines
# Learning baselines (the baselines issue): PPO with a short observation history, and PPO with an LSTM policy.
# Both train with the paper's PPO hyperparameters (jedp/data/ppo.yml); neither is in the default study.
register(
    Method(
        name="framestack-ppo",
        label="FrameStack-PPO",
        color="tab:green",
        wrap=lambda env, settings: StackedObservations(env, FRAME_STACK),
        observation_dim=lambda settings: FRAME_STACK * OBS_LAYOUT.dim,
        observation_flags=lambda settings: "--method framestack-ppo",
        in_default_study=False,
    )
)
register(
    Method(
        name="recurrent-ppo",
        label="Recurrent-PPO",
        color="tab:purple",
        wrap=lambda env, settings: env,
        observation_dim=lambda settings: OBS_LAYOUT.dim,
        observation_flags=lambda settings: "--method recurrent-ppo",
        algorithm="sb3_contrib.RecurrentPPO",
        in_default_study=False,
        # One 256-unit LSTM each for actor and critic (sb3-contrib's defaults, spelled out), then the paper's
        # MLP heads (net_arch of ppo.yml).
        policy="MlpLstmPolicy",
        policy_kwargs=(("lstm_hidden_size", 256), ("n_lstm_layers", 1), ("enable_critic_lstm", True)),
        recurrent=True,
    )
)
