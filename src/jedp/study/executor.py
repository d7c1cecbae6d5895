"""Executors run a grid of stages, each after its dependencies. ``LocalExecutor``: in order, in-process.

A distributed executor implements the same ``run``: ``jedp.study.ray_executor.RayExecutor`` submits each
stage as a Ray task once its dependencies' outputs exist, with those outputs (run folders, shipped as files)
as the task's inputs. It needs ``run_stage`` to be the session's ``StageRunner``: the driver keeps the
study folder's book-keeping, while the stage runs in a ``StageRunner`` of its worker.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any, Protocol

from jedp.study.stages import Stage

StageFn = Callable[[Stage, Mapping[str, Any]], Any]
"""Runs one stage given its keyword arguments (params with inputs resolved); returns its output."""


def dependency_order(stages: Sequence[Stage]) -> list[Stage]:
    """The stages, each after every stage it depends on; otherwise in the given order (stable)."""
    keys = [s.key for s in stages]
    if len(set(keys)) != len(keys):
        raise ValueError(f"duplicate stage keys: {sorted({k for k in keys if keys.count(k) > 1})}")
    for s in stages:
        missing = [d for d in s.deps if d not in keys]
        if missing:
            raise ValueError(f"stage {s.key!r} depends on unknown stages {missing}")
    pending, done, order = list(stages), set(), []
    while pending:
        ready = next((i for i, s in enumerate(pending) if all(d in done for d in s.deps)), None)
        if ready is None:
            raise ValueError(f"dependency cycle among {[s.key for s in pending]}")
        stage = pending.pop(ready)
        order.append(stage)
        done.add(stage.key)
    return order


def critical_path(stages: Sequence[Stage]) -> dict[str, float]:
    """Each stage's cost (steps x ``step_cost``) plus that of the longest chain of stages waiting on it: the
    order a scheduler with more ready stages than CPUs starts them in, so that the chain bounding the run
    starts first (a JEDP-RL training before a PPO-RL one of as many steps: its steps cost 3 times as much) and
    a stage nothing waits on (a controller's evaluation) fills the CPUs that chains leave idle."""
    order = dependency_order(stages)
    children: dict[str, list[str]] = {s.key: [] for s in order}
    for s in order:
        for dep in s.deps:
            children[dep].append(s.key)
    path: dict[str, float] = {}
    for s in reversed(order):
        path[s.key] = s.steps * s.step_cost + max((path[c] for c in children[s.key]), default=0.0)
    return path


def resolve(stage: Stage, outputs: Mapping[str, Any]) -> dict[str, Any]:
    """The stage's keyword arguments: its params, plus each input set to its dependency's output."""
    return {**stage.params, **{name: outputs[dep] for name, dep in stage.inputs.items()}}


class Executor(Protocol):
    """Runs a grid of stages."""

    def run(self, stages: Sequence[Stage], run_stage: StageFn) -> dict[str, Any]:
        """Run every stage with ``run_stage`` after its dependencies; return the outputs by stage key (in the
        order of ``stages``' dependency order, whatever order they finished in)."""
        ...


class LocalExecutor:
    """Runs the stages one after another in this process, in dependency order."""

    def run(self, stages: Sequence[Stage], run_stage: StageFn) -> dict[str, Any]:
        outputs: dict[str, Any] = {}
        for stage in dependency_order(stages):
            outputs[stage.key] = run_stage(stage, resolve(stage, outputs))
        return outputs
