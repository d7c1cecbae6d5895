"""``TrainConfig``: everything that defines a training run (saved as ``config.yaml`` in its run folder)."""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field
from typing import Any

from jedp.jacobian.estimator import DEFAULT_DELTA, DEFAULT_RIDGE
from jedp.methods import get_method, method_names

VEC_ENVS = ("auto", "thread", "subproc", "dummy")
ROLLOUTS = ("auto", "lockstep", "async")
#: What a run or study folder written before ``rollout="auto"`` existed trained with (it names no ``rollout``).
LEGACY_ROLLOUT = "lockstep"
#: The rollout of ``jedp train`` and of a new study: ``auto`` since the learning check of async rollouts
#: (``benchmarks/results/rollout_learning_check.md``) is powered for +-10 SR points and excludes a 10-point loss
#: (2026-12-24); ``lockstep`` before. A study folder keeps the rollout it was made with (``study_rollout``).
DEFAULT_ROLLOUT = "auto"


def supports_async(method: str) -> bool:
    """Asynchronous rollouts are built for SB3's PPO (Gaussian policy, no gSDE): every method but the LSTM one."""
    return get_method(method).algorithm == "stable_baselines3.PPO"


def auto_rollout(method: str, n_envs: int) -> str:
    """What ``rollout="auto"`` is for ``method`` with ``n_envs`` envs (see :func:`resolve_rollout`)."""
    return "async" if n_envs > 1 and supports_async(method) else "lockstep"


def lockstep_vec_env(n_envs: int) -> str:
    """The vec env ``vec_env="auto"`` means for lockstep rollouts: envs in threads, or one env in-process."""
    return "thread" if n_envs > 1 else "dummy"


def resolve_rollout(cfg: TrainConfig) -> TrainConfig:
    """``cfg`` with ``rollout="auto"`` and ``vec_env="auto"`` made concrete, as a new run records them.

    ``auto`` rollouts are ``async`` in actor processes (``vec_env="subproc"``) for a PPO method with more than
    one env, where they reach 0.81 (PPO-RL) and 0.90 (JEDP-RL) of the two-process bound on Stomach-v1 against
    lockstep threads' 0.54 / 0.72 (``benchmarks/results/train_throughput.md``), and learn as well
    (``benchmarks/results/rollout_learning_check.md``); ``lockstep`` otherwise (one env, or ``recurrent-ppo``).
    ``vec_env="auto"`` is then ``subproc`` for async, ``thread`` for lockstep with more than one env.
    An explicit ``rollout`` or ``vec_env`` is kept.
    """
    rollout = auto_rollout(cfg.method, cfg.n_envs) if cfg.rollout == "auto" else cfg.rollout
    vec_env = cfg.vec_env
    if vec_env == "auto":
        vec_env = "subproc" if rollout == "async" else lockstep_vec_env(cfg.n_envs)
    return dataclasses.replace(cfg, rollout=rollout, vec_env=vec_env)


def check_steps(steps: int) -> int:
    """The one rule and wording for a step count (``--steps`` of train and evaluate, ``TrainConfig.steps``)."""
    if not isinstance(steps, int | float) or steps != steps or steps < 1:
        raise ValueError(f"--steps must be >= 1, got {steps}")
    return int(steps)


def default_jacobian_settings() -> dict[str, Any]:
    return {"delta": DEFAULT_DELTA, "ridge": DEFAULT_RIDGE, "mode": "physical"}


@dataclass
class TrainConfig:
    """Everything that defines a training run (saved as ``config.yaml`` in the run folder)."""

    method: str = "jedp"
    """A registered method (``jedp.methods``; ``Method.summary`` says what each is): the paper's ``ppo``
    (PPO-RL, 15-D observation) and ``jedp`` (JEDP-RL: the observation augmented with vec(J)); the baselines
    ``framestack-ppo`` (the last 4 observations) and ``recurrent-ppo`` (an LSTM policy); the JEDP ablations
    ``jedp-drift`` (drift-corrected J), ``jedp-adaptive`` (probe only when J mispredicts the tip, Broyden
    updates otherwise), ``jedp-oracle`` (the drift-corrected snapshot J: an upper bound, not realizable) and
    ``ppo-absolute`` / ``jedp-absolute`` (the paper-literal 18-D observation with the absolute tip and target
    positions, ``EndoscopeEnv(observation="absolute")``)."""
    env_id: str = "JEDP/Stomach-v0"
    """Registered environment id."""
    steps: int = 100_000
    """Total environment steps (summed over the vectorized envs)."""
    seed: int = 0
    """Seed of PPO and of the environments (env i gets seed + i)."""
    n_envs: int = field(default_factory=lambda: os.cpu_count() or 1)
    """Parallel environments (see ``vec_env``)."""
    out: str = "runs"
    """Parent folder of the run folder."""
    hyperparams: str | None = None
    """rl-zoo3-style YAML of PPO hyperparameters (default: jedp/data/ppo.yml)."""
    checkpoint_every: int = 20_000
    """Environment steps between atomic checkpoints (taken between rollouts, after PPO's update)."""
    checkpoint_every_s: float = 120.0
    """Wall-clock seconds between checkpoints, whichever of the two comes first."""
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    """Keyword arguments for ``gym.make`` (e.g. young_modulus, peristalsis_scale, target_list)."""
    jacobian: dict[str, Any] = field(default_factory=default_jacobian_settings)
    """The method's settings: JacobianExploration's keyword arguments for ``jedp`` and every ``jedp-*``
    variant (e.g. ``features``, and ``threshold_mm`` for ``jedp-adaptive``; a variant's defining argument,
    such as ``drift_correction``, is set by the method itself); unused by the PPO methods."""
    finetune_from: str | None = None
    """Run folder whose final model (and normalization) initializes this run."""
    vec_env: str = "auto"
    """``thread`` (envs stepped in parallel threads: MuJoCo releases the GIL), ``subproc`` (SB3's
    SubprocVecEnv, one process per env), ``dummy`` (sequential) or ``auto`` (thread when n_envs > 1)."""
    rollout: str = LEGACY_ROLLOUT
    """``lockstep`` (SB3's rollouts: the policy acts on all envs, then all step), ``async`` (each env runs its
    own policy-and-step loop, in a thread, or with ``vec_env="subproc"`` in its worker process on a copy of the
    policy; observation statistics frozen within a rollout; PPO methods only: ``jedp.train.async_rollouts``)
    or ``auto`` (async in actor processes where the method and env count allow, else lockstep;
    :func:`resolve_rollout`, which a new run's ``config.yaml`` records). This field's default stays
    ``lockstep`` whatever ``DEFAULT_ROLLOUT`` (the CLI's and a new study's) becomes, so a ``TrainConfig`` built
    in code, or from a stage or config written before ``auto``, trains as it did."""

    def __post_init__(self) -> None:
        if self.method not in method_names():
            raise ValueError(f"method must be one of {method_names()}, got {self.method!r}")
        check_steps(self.steps)
        if self.n_envs < 1:
            raise ValueError(f"n_envs must be >= 1, got {self.n_envs}")
        if not self.checkpoint_every_s > 0:
            raise ValueError(f"checkpoint_every_s must be > 0, got {self.checkpoint_every_s}")
        if self.vec_env not in VEC_ENVS:
            raise ValueError(f"vec_env must be one of {VEC_ENVS}, got {self.vec_env!r}")
        if self.rollout not in ROLLOUTS:
            raise ValueError(f"rollout must be one of {ROLLOUTS}, got {self.rollout!r}")
        if self.rollout == "async" and not supports_async(self.method):
            raise ValueError(
                f"rollout 'async' is built for PPO; method {self.method!r} uses {get_method(self.method).algorithm}"
            )
