"""What one study is: its budget, seeds, methods and the two anatomies it trains in and transfers to."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any

from jedp.controllers import CONTROLLERS
from jedp.methods import METHODS, get_method
from jedp.methods.registry import default_study_methods
from jedp.runs.config import DEFAULT_ROLLOUT, LEGACY_ROLLOUT, ROLLOUTS, supports_async
from jedp.study.budgets import BUDGETS, Budget, study_budget

TRAIN_ENV = "JEDP/Stomach-v2"
"""Default training anatomy: training, Fig. 3, Tables I and II (v2: the paper's 250 ms decisions and reach, the
shaft on the wall)."""
TRANSFER_ENV = "JEDP/Vessel-v2"
"""Default unseen anatomy: zero-shot evaluation, fine-tuning and Fig. 5 (v2: started in the aorta, targets at
the closed iliac ends)."""
V2_ENVS = (TRAIN_ENV, TRANSFER_ENV)
"""The v2 study's anatomies (``jedp reproduce --anatomies v2``, the default)."""
V0_ENVS = ("JEDP/Stomach-v0", "JEDP/Vessel-v0")
"""The v0 study's anatomies (``jedp reproduce --anatomies v0``): no wall contact; fast, for the pipeline's tests."""
V1_ENVS = ("JEDP/Stomach-v1", "JEDP/Vessel-v1")
"""The v1 study's anatomies (``jedp reproduce --anatomies v1``, ``docs/study_v1``): 60 ms decisions, episodes
from the cardia."""
DEFAULT_ANATOMIES = "v2"
"""``jedp reproduce``'s default ``--anatomies``."""
ANATOMY_SETS = {"v2": V2_ENVS, "v1": V1_ENVS, "v0": V0_ENVS}
"""``jedp reproduce --anatomies KEY``: (training env, transfer env)."""


def registered_methods() -> tuple[str, ...]:
    """The registry's methods that the study trains by default (``Method.in_default_study``), in order."""
    return default_study_methods()


@dataclass(frozen=True)
class StudyConfig:
    """The settings of one ``jedp reproduce`` study."""

    budget: str = "quick"
    """A key of ``BUDGETS``."""
    seeds: int = 1
    """Training seeds per method (0 .. seeds-1); >= 2 gives bootstrap CIs in the report."""
    methods: tuple[str, ...] = field(default_factory=registered_methods)
    """Registered methods to train and compare."""
    train_env: str = TRAIN_ENV
    """Env id of the training anatomy."""
    transfer_env: str = TRANSFER_ENV
    """Env id of the anatomy the policies transfer to (zero-shot, then fine-tuned)."""
    n_envs: int = 2
    """Parallel envs of each training run. Pinned, not the machine's cores: the env count changes PPO's
    rollouts, so a study must give the same results on a laptop, a cluster driver or a Ray worker."""
    controllers: tuple[str, ...] = ()
    """Registered non-learning controllers (``jedp.controllers``) to evaluate beside the methods: each in Table I,
    Table II and the transfer anatomy zero-shot, on every seed's evaluation sequence (no training, no
    fine-tuning), so their rows are paired by seed with the methods' in the statistics."""
    rollout: str = DEFAULT_ROLLOUT
    """Rollout collection of every training (``TrainConfig.rollout``): ``lockstep`` (SB3's), ``async`` (one
    policy-and-step loop per env in actor processes, observation statistics frozen within a rollout; PPO
    methods only) or ``auto`` (async for every method that supports it, lockstep for the others; the default since
    the learning check was powered). A folder
    from before ``auto`` (its ``state.json`` without ``rollout``) is a lockstep study and resumes as one
    (``jedp.study.run.folder_rollout``)."""

    def __post_init__(self) -> None:
        if self.budget not in BUDGETS:
            raise ValueError(f"budget must be one of {sorted(BUDGETS)}, got {self.budget!r}")
        if self.n_envs < 1:
            raise ValueError(f"n_envs must be >= 1, got {self.n_envs}")
        if self.seeds < 1:
            raise ValueError(f"seeds must be >= 1, got {self.seeds}")
        if self.rollout not in ROLLOUTS:
            raise ValueError(f"rollout must be one of {ROLLOUTS}, got {self.rollout!r}")
        if not self.methods or len(set(self.methods)) != len(self.methods):
            raise ValueError(f"methods must be distinct and at least one, got {self.methods}")
        for m in self.methods:
            method = get_method(m)  # a one-line error naming the registered methods
            if self.rollout == "async" and not supports_async(m):
                raise ValueError(f"rollout 'async' is built for PPO; method {m!r} uses {method.algorithm}")
        if len(set(self.controllers)) != len(self.controllers):
            raise ValueError(f"controllers must be distinct, got {self.controllers}")
        for c in self.controllers:
            if c not in CONTROLLERS:
                raise ValueError(f"unknown controller {c!r}; registered: {', '.join(CONTROLLERS)}")
            if c in METHODS:  # stage keys and result rows are named by method or controller alone
                raise ValueError(f"{c!r} names both a method and a controller")

    @property
    def steps(self) -> Budget:
        return study_budget(self.budget, self.train_env)

    @classmethod
    def from_settings(cls, settings: Mapping[str, Any]) -> StudyConfig:
        """The config whose ``settings()`` these are (a key an older folder did not write takes the default)."""
        names = {f.name for f in fields(cls)}
        settings = {"rollout": LEGACY_ROLLOUT, **settings}
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in settings.items() if k in names})

    def settings(self) -> dict[str, Any]:
        """What a report folder's ``state.json`` pins: resuming with other settings is refused."""
        return {
            "budget": self.budget,
            "seeds": self.seeds,
            "methods": list(self.methods),
            "train_env": self.train_env,
            "transfer_env": self.transfer_env,
            "n_envs": self.n_envs,
            # Only when not the old default (none, lockstep), so that folders from before the option resume.
            **({"controllers": list(self.controllers)} if self.controllers else {}),
            **({"rollout": self.rollout} if self.rollout != LEGACY_ROLLOUT else {}),
        }
