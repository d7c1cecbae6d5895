"""A stage: one unit of study work (a training, a fine-tune or an evaluation), described entirely by data.

An executor needs nothing but the stage to run it: its kind says which runner, its params are that
runner's keyword arguments (plain JSON values), and its inputs name the stages whose outputs (run
folders) fill the remaining arguments. So the same stage can run in this process or as a remote task.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

TRAIN = "train"
"""Train a new policy: params are ``TrainConfig`` fields; the output is the run folder."""
FINETUNE = "finetune"
"""Fine-tune a trained policy: as ``TRAIN``, with input ``finetune_from``."""
EVALUATE = "evaluate"
"""Evaluate a run: params are ``evaluate_run`` keyword arguments, input ``run_dir``; the output is the
evaluation's JSON result."""
KINDS = (TRAIN, FINETUNE, EVALUATE)


@dataclass(frozen=True)
class Stage:
    """One node of the study's grid of stages."""

    kind: str
    """One of ``KINDS``."""
    key: str
    """Unique name: the stage's entry in ``state.json`` and the file name of an evaluation."""
    params: Mapping[str, Any]
    """Keyword arguments of the stage's runner (JSON values only)."""
    inputs: Mapping[str, str] = field(default_factory=dict)
    """Argument name -> key of the stage whose output it takes: the stage's dependencies."""
    steps: int = 0
    """Environment steps the stage runs (the progress bar's share)."""
    method: str = ""
    """The method it trains or evaluates."""
    seed: int = 0
    """The training seed it belongs to."""
    condition: str = ""
    """Evaluations: a condition key (``jedp.study.conditions``), ``zero_shot`` or ``finetuned``."""
    step_cost: float = 1.0
    """Relative cost of one of its steps (``Method.step_cost``): scheduling weight only."""

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"stage {self.key!r}: kind must be one of {KINDS}, got {self.kind!r}")

    @property
    def deps(self) -> tuple[str, ...]:
        """Keys of the stages that must finish first."""
        return tuple(self.inputs.values())

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "key": self.key,
            "params": dict(self.params),
            "inputs": dict(self.inputs),
            "steps": self.steps,
            "method": self.method,
            "seed": self.seed,
            "condition": self.condition,
            "step_cost": self.step_cost,
        }
