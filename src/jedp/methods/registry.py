"""The method registry: the paper's PPO-RL and JEDP-RL, the FrameStack-PPO and Recurrent-PPO baselines, and the
JEDP ablations (drift-corrected J, adaptive exploration, the oracle J, the paper-literal absolute observation),
the learners that use J as the resolved-rate controllers do (a feature, a residual policy), JEDP-RL on a realizable
probing that is informative in contact (``jedp-loop``), and the noise-input control (JEDP-RL's input width without
its information)."""

from __future__ import annotations

import dataclasses
import importlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym

from jedp.envs.layout import ABSOLUTE_OBS_LAYOUT, ACT_DIM, OBS_LAYOUT
from jedp.jacobian.wrapper import DEFAULT_THRESHOLD_MM, JacobianExploration, augmented_dim
from jedp.methods.framestack import FRAME_STACK, StackedObservations
from jedp.methods.noise_inputs import NoiseInputs
from jedp.methods.resolved_rate import ResidualResolvedRate, ResolvedRateFeature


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
    """Wraps a base env (a fresh ``gym.make``) for this method, given the run's method settings
    (``TrainConfig.jacobian``). A method with ``env_kwargs`` makes the env again with them when the base env
    was made without (so every caller's ``wrap(gym.make(...))`` gets the method's env)."""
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
    summary: str = ""
    """One line on what the method is (``jedp train --method``'s help)."""
    step_cost: float = 1.0
    """MuJoCo steps per RL step relative to a plain env step: how a scheduler weighs the method's stages
    (``jedp.study.executor.critical_path``), nothing else. JEDP variants probe before every decision."""
    fixed_settings: tuple[tuple[str, Any], ...] = ()
    """Method settings (``TrainConfig.jacobian``) that the method itself sets, replacing whatever the run's
    settings say (the generic defaults always carry ``mode="physical"``): :meth:`resolve_settings` applies them
    and a new run's config records the result."""
    env_kwargs: tuple[tuple[str, Any], ...] = ()
    """Keyword arguments of ``gym.make`` that the method's env needs, over the run's ``env_kwargs`` (e.g. the
    absolute observation, ``("observation", "absolute")``); :meth:`make_env` passes them."""

    def resolve_settings(self, settings: Mapping[str, Any]) -> dict[str, Any]:
        """The run's method settings with the method's ``fixed_settings`` in place."""
        return {**settings, **dict(self.fixed_settings)}

    def check_env_kwargs(self, env_kwargs: Mapping[str, Any]) -> None:
        """Raise ``ValueError`` when a run's ``env_kwargs`` contradict the method's (checked before a run folder
        exists, so a refused run leaves nothing behind)."""
        own = dict(self.env_kwargs)
        for key, value in own.items():
            if key in env_kwargs and env_kwargs[key] != value:
                raise ValueError(
                    f"--method {self.name} makes its env with {key}={value!r}, got {key}={env_kwargs[key]!r}"
                )
        observation = env_kwargs.get("observation", "relative")
        if "observation" not in own and observation != "relative":
            raise ValueError(_relative_only(self.name, observation))

    def make_env(self, env_id: str, env_kwargs: Mapping[str, Any], settings: Mapping[str, Any]) -> gym.Env:
        """``gym.make(env_id, **env_kwargs)`` with the method's own ``env_kwargs``, wrapped for the method (one
        env built; ``wrap(gym.make(...))`` gives the same env, building it twice when the method has
        ``env_kwargs``). A run's ``env_kwargs`` that contradict the method's raise ``ValueError``."""
        self.check_env_kwargs(env_kwargs)
        return self.wrap(gym.make(env_id, **{**env_kwargs, **dict(self.env_kwargs)}), settings)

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
        """The algorithm's ``load`` on CPU (``jedp.runs.load_model`` guards it against corrupt files)."""
        return self.algorithm_class().load(path, device="cpu", **kwargs)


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


def _observation_of(env: gym.Env) -> str:
    return getattr(env.unwrapped, "observation_mode", "relative")


def _relative_only(method: str, observation: str) -> str:
    return (
        f"--method {method} reads the relative (tip - target) observation, but the env was made with "
        f"observation={observation!r}: use --method ppo-absolute or jedp-absolute"
    )


def _relative(env: gym.Env, method: str) -> gym.Env:
    """``env`` itself, refused when it was made with another observation than the relative one."""
    if _observation_of(env) != "relative":
        raise ValueError(_relative_only(method, _observation_of(env)))
    return env


def _remade(env: gym.Env, kwargs: Mapping[str, Any]) -> gym.Env:
    """``env`` when its ``gym.make`` arguments already include ``kwargs``; otherwise it is closed and made
    again from its spec with them (same id, arguments and wrappers). Called on a fresh env, before reset."""
    spec = env.spec
    if spec is None:
        raise ValueError(f"cannot remake an env without a spec: make it with {dict(kwargs)}")
    if all(k in spec.kwargs and spec.kwargs[k] == v for k, v in kwargs.items()):
        return env
    env.close()
    return gym.make(dataclasses.replace(spec, kwargs={**spec.kwargs, **kwargs}))


def _jacobian(**fixed: Any) -> Callable[[gym.Env, Mapping[str, Any]], gym.Env]:
    """A JEDP wrap: ``JacobianExploration(env, **settings)`` with the method's own ``fixed`` arguments, which
    settings may repeat but not contradict."""

    def wrap(env: gym.Env, settings: Mapping[str, Any]) -> gym.Env:
        for key, value in fixed.items():
            if key in settings and settings[key] != value:
                raise ValueError(f"this method sets {key}={value!r}; its settings say {key}={settings[key]!r}")
        return JacobianExploration(env, **{**settings, **fixed})

    return wrap


_jedp_wrap = _jacobian()
_ABSOLUTE = (("observation", "absolute"),)


#: A JEDP RL step's MuJoCo steps over a plain one's: the step's 12 substeps, 5 probes and the return move of
#: 20 ms each (4 substeps at 5 ms) make 36 (train_throughput.md); a drift-corrected J adds a reference probe.
JEDP_STEP_COST = 36 / 12
DRIFT_STEP_COST = 40 / 12


def _jedp_flags(method: str) -> Callable[[Mapping[str, Any]], str]:
    return lambda settings: f"--method {method} --features {settings.get('features', 'all')}"


register(
    Method(
        name="ppo",
        label="PPO-RL",
        color="tab:blue",
        summary="the paper's PPO-RL: PPO on the 15-D observation",
        wrap=lambda env, settings: _relative(env, "ppo"),
        observation_dim=lambda settings: OBS_LAYOUT.dim,
        observation_flags=lambda settings: "--method ppo",
    )
)
register(
    Method(
        name="jedp",
        label="JEDP-RL",
        color="tab:red",
        summary="the paper's JEDP-RL: PPO on the observation plus vec(J), J probed before every decision",
        wrap=lambda env, settings: _jedp_wrap(_relative(env, "jedp"), settings),
        observation_dim=lambda settings: augmented_dim(settings.get("features", "all")),
        observation_flags=_jedp_flags("jedp"),
        settings_keys=("features",),
        step_cost=JEDP_STEP_COST,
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
        summary="baseline: PPO on the last 4 observations stacked (60-D)",
        wrap=lambda env, settings: StackedObservations(_relative(env, "framestack-ppo"), FRAME_STACK),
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
        summary="baseline: PPO with an LSTM policy (sb3-contrib's RecurrentPPO) on the 15-D observation",
        wrap=lambda env, settings: _relative(env, "recurrent-ppo"),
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


# ---------------------------------------------------------------------------------------------- ablations
# JEDP ablations (the baselines issue), all with the paper's PPO hyperparameters and out of the default study.
# The method settings (TrainConfig.jacobian: delta, ridge, mode, features, ...) apply to each JEDP variant as
# to jedp; what makes the variant is fixed by it (see JacobianExploration's module doc for the mechanics).
_drift_wrap = _jacobian(drift_correction=True)
_adaptive_wrap = _jacobian(exploration="adaptive")
#: The oracle J: rewound probes with the zero-action reference, whatever the run's mode says.
_ORACLE = (("mode", "snapshot"), ("drift_correction", True))


def _adaptive(env: gym.Env, settings: Mapping[str, Any]) -> gym.Env:
    # threshold_mm from the settings (jedp train --threshold-mm), else the wrapper's default, 0.5 mm. Measured
    # with uniform random actions (4 episodes, seeds 0-3): on JEDP/Stomach-v0 a step moves the tip by ~1 mm
    # (median) and the J probed just before it predicts that motion to a median miss of 0.39 mm (90th
    # percentile 0.76 mm). 0.5 mm thus keeps J while it predicts about as well as a fresh probe does and
    # re-probes when it does clearly worse (28 % of the decisions probed, probe path halved); it is also a
    # sixth of the 3 mm success radius. On JEDP/Stomach-v1 the wall target's peristaltic motion alone makes
    # the relative tip miss by ~1 mm (median, fresh J), so ~82 % of the decisions still probe there.
    return _adaptive_wrap(_relative(env, "jedp-adaptive"), {"threshold_mm": DEFAULT_THRESHOLD_MM, **settings})


register(
    Method(
        name="jedp-drift",
        label="JEDP-RL (drift-corrected J)",
        color="tab:orange",
        summary="ablation: JEDP-RL with drift-corrected J (a zero-action reference probe's motion is "
        "subtracted from every probe's)",
        wrap=lambda env, settings: _drift_wrap(_relative(env, "jedp-drift"), settings),
        observation_dim=lambda settings: augmented_dim(settings.get("features", "all")),
        observation_flags=_jedp_flags("jedp-drift"),
        settings_keys=("features",),
        step_cost=DRIFT_STEP_COST,
        in_default_study=False,
    )
)
register(
    Method(
        name="jedp-adaptive",
        label="JEDP-RL (adaptive exploration)",
        color="tab:brown",
        summary="ablation: JEDP-RL that probes only when J mispredicts the last step's tip motion by "
        ">= --threshold-mm, else updates J by Broyden's rule",
        wrap=_adaptive,
        observation_dim=lambda settings: augmented_dim(settings.get("features", "all")),
        observation_flags=_jedp_flags("jedp-adaptive"),
        settings_keys=("features",),
        step_cost=JEDP_STEP_COST,
        in_default_study=False,
    )
)
register(
    Method(
        name="jedp-oracle",
        label="JEDP-RL (oracle J)",
        color="tab:olive",
        summary="upper bound: JEDP-RL on the drift-corrected snapshot J (rewound probes with a zero-action "
        "reference: the drift-free J of a frozen instant; a simulator oracle, not realizable)",
        # The method's own settings replace the run's (Method.resolve_settings), so no contradiction can reach it.
        wrap=lambda env, settings: _jedp_wrap(_relative(env, "jedp-oracle"), {**settings, **dict(_ORACLE)}),
        observation_dim=lambda settings: augmented_dim(settings.get("features", "all")),
        observation_flags=_jedp_flags("jedp-oracle"),
        settings_keys=("features",),
        # The step's 12 substeps and 6 rewound probes of 4 (the reference and one per DOF; no return move).
        step_cost=JEDP_STEP_COST,
        in_default_study=False,
        fixed_settings=_ORACLE,
    )
)


# ----------------------------------------------------------------------------- a realizable probing in contact
#: The probing issue's best realizable probing (benchmarks/results/probing_schemes_noise0.md / _noise014.md):
#: the paper's moves at 0.3 instead of 0.05, read by least squares with a drift term; tip-J cosine with the
#: decision-level J 0.87 (noise 0) and 0.72 (0.14 mm tip noise) against the paper's 0.44 and 0.22, at the
#: paper's six probe periods. The controllers' ``jacobian-loop`` probes the same way.
_LOOP = (("mode", "physical"), ("probing", "loop"), ("delta", 0.3))
register(
    Method(
        name="jedp-loop",
        label="JEDP-RL (loop probing)",
        color="crimson",
        summary="JEDP-RL on a realizable probing that is informative in contact: the paper's probe moves at 0.3, "
        "read by least squares with a drift term (probing='loop'); the same probing time as the paper's",
        wrap=lambda env, settings: _jedp_wrap(_relative(env, "jedp-loop"), {**settings, **dict(_LOOP)}),
        observation_dim=lambda settings: augmented_dim(settings.get("features", "all")),
        observation_flags=_jedp_flags("jedp-loop"),
        settings_keys=("features",),
        step_cost=JEDP_STEP_COST,
        in_default_study=False,
        fixed_settings=_LOOP,
    )
)


# ----------------------------------------------------------------------------- J used as the controllers use it
# The resolved-rate action on the paper's physical J (jedp.methods.resolved_rate), as a feature and as the base
# of a residual policy; both realizable, both out of the default study. Their observation is [o, a_rr]: vec(J)
# stays out because 75 extra inputs cost PPO most of its SR whatever they hold (benchmarks/results/input_width.md).
#: The residual policy's initial exploration (std e^-2 = 0.14 of the +-0.4 action box, where PPO-RL's is
#: e^-0.5 = 0.61): residual RL starts near its base controller (Silver et al. 2018, Johannink et al. 2019);
#: at PPO-RL's std the noise alone would swamp the resolved-rate action it corrects.
RESIDUAL_LOG_STD_INIT = -2.0


def _rr_wrap(name: str, env: gym.Env, settings: Mapping[str, Any]) -> ResolvedRateFeature:
    return ResolvedRateFeature(_jedp_wrap(_relative(env, name), settings), jacobian_inputs=False)


def _rr_dim(settings: Mapping[str, Any]) -> int:
    return OBS_LAYOUT.dim + ACT_DIM


register(
    Method(
        name="jedp-rr",
        label="PPO + resolved-rate feature",
        color="tab:gray",
        summary="PPO-RL whose observation also holds the resolved-rate action 0.8 pinv(J_tip^T)(target - tip) on "
        "the paper's physical probed J (20 inputs; vec(J) itself is not fed)",
        wrap=lambda env, settings: _rr_wrap("jedp-rr", env, settings),
        observation_dim=_rr_dim,
        observation_flags=_jedp_flags("jedp-rr"),
        settings_keys=("features",),
        step_cost=JEDP_STEP_COST,
        in_default_study=False,
    )
)
register(
    Method(
        name="jedp-residual",
        label="Residual PPO on resolved rate",
        color="gold",
        summary="a residual policy: PPO's action added to the resolved-rate action on the probed J (the "
        "jedp-rr observation, initial std 0.14); a zero policy is the jacobian-physical controller",
        wrap=lambda env, settings: ResidualResolvedRate(_rr_wrap("jedp-residual", env, settings)),
        observation_dim=_rr_dim,
        observation_flags=_jedp_flags("jedp-residual"),
        settings_keys=("features",),
        step_cost=JEDP_STEP_COST,
        in_default_study=False,
        policy_kwargs=(("log_std_init", RESIDUAL_LOG_STD_INIT),),
    )
)
#: JEDP-RL's J inputs (5 actions x 15 features): the control's noise width.
_J_WIDTH = augmented_dim("all") - OBS_LAYOUT.dim
register(
    Method(
        name="ppo-noise",
        label="PPO-RL + 75 noise inputs",
        color="darkgreen",
        summary="control: PPO-RL with JEDP-RL's input width filled by i.i.d. N(0, 1) noise (does width alone hurt?)",
        wrap=lambda env, settings: NoiseInputs(_relative(env, "ppo-noise"), _J_WIDTH),
        observation_dim=lambda settings: OBS_LAYOUT.dim + _J_WIDTH,
        observation_flags=lambda settings: "--method ppo-noise",
        in_default_study=False,
    )
)
register(
    Method(
        name="ppo-absolute",
        label="PPO-RL (absolute obs.)",
        color="tab:cyan",
        summary="ablation: PPO-RL on the paper-literal 18-D observation (absolute tip and target positions)",
        wrap=lambda env, settings: _remade(env, dict(_ABSOLUTE)),
        observation_dim=lambda settings: ABSOLUTE_OBS_LAYOUT.dim,
        observation_flags=lambda settings: "--method ppo-absolute",
        in_default_study=False,
        env_kwargs=_ABSOLUTE,
    )
)
register(
    Method(
        name="jedp-absolute",
        label="JEDP-RL (absolute obs.)",
        color="tab:pink",
        summary="ablation: JEDP-RL on the paper-literal 18-D observation",
        wrap=lambda env, settings: _jedp_wrap(_remade(env, dict(_ABSOLUTE)), settings),
        observation_dim=lambda settings: augmented_dim(settings.get("features", "all"), ABSOLUTE_OBS_LAYOUT),
        observation_flags=_jedp_flags("jedp-absolute"),
        settings_keys=("features",),
        step_cost=JEDP_STEP_COST,
        in_default_study=False,
        env_kwargs=_ABSOLUTE,
    )
)
