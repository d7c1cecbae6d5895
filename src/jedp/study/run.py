"""``run_study``: the whole study (training, fine-tuning, evaluations) into one resumable report folder.

For every seed: train each method in the training anatomy; Table I (targetlist_B); Table II (doubled
peristalsis with altered tissue, robot E = 10000, E = 25000); transfer-anatomy zero-shot; fine-tuning in
the transfer anatomy and re-evaluation. The report (``jedp.report``) is written from the returned
results and info.

Everything a stage produces is recorded in ``DIR/state.json`` as soon as it exists, so an interrupted
study reuses finished runs and evaluations and resumes a half-done training from its checkpoint. The
executor decides where stages run (``LocalExecutor``: here, in order; ``RayExecutor``: as Ray tasks); the
folder and its state are the same either way.
"""

from __future__ import annotations

import os
import platform
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

from jedp.runs.config import DEFAULT_ROLLOUT, LEGACY_ROLLOUT
from jedp.runs.machine import machine_info
from jedp.study.conditions import TABLE1, TABLE2
from jedp.study.config import ANATOMY_SETS, DEFAULT_ANATOMIES, StudyConfig
from jedp.study.executor import Executor, LocalExecutor
from jedp.study.grid import build_grid
from jedp.study.progress import Progress
from jedp.study.results import collect_results
from jedp.study.runner import StageRunner
from jedp.study.state import Study, read_state_file


def folder_settings(out: str | Path) -> dict[str, Any] | None:
    """The settings the study folder ``out`` pinned in its ``state.json``; None for a new folder."""
    path = Path(out) / "state.json"
    return read_state_file(path).get("settings") if path.exists() else None


def folder_rollout(out: str | Path) -> str | None:
    """The rollout the study folder ``out`` was made with (``lockstep`` for one from before the option, whose
    ``state.json`` names none); None for a new folder."""
    prev = folder_settings(out)
    return prev.get("rollout", LEGACY_ROLLOUT) if prev else None


def study_rollout(requested: str | None, out: str | Path) -> str:
    """The rollout a study in ``out`` runs with, so that one folder never mixes rollout collections: the
    requested one (refused when the folder was made with another), else the folder's, else ``DEFAULT_ROLLOUT``."""
    made_with = folder_rollout(out)
    if requested is not None and made_with is not None and requested != made_with:
        raise ValueError(f"{out} holds a study made with --rollout {made_with}; use another --out for {requested}")
    return requested or made_with or DEFAULT_ROLLOUT


def study_anatomies(requested: str | None, out: str | Path) -> str:
    """The ``ANATOMY_SETS`` key a study in ``out`` runs on: the requested one, else the one the folder was made
    with (a v1 folder from before v2 became the default resumes as v1), else ``DEFAULT_ANATOMIES``. A request
    that differs from the folder's is refused by the settings check when the study starts."""
    if requested is not None:
        return requested
    prev = folder_settings(out)
    if prev:
        envs = (prev.get("train_env"), prev.get("transfer_env"))
        for key, pair in ANATOMY_SETS.items():
            if tuple(pair) == envs:
                return key
    return DEFAULT_ANATOMIES


def for_folder(config: StudyConfig, out: str | Path) -> StudyConfig:
    """``config`` with the rollout of the study folder ``out`` where it has one (:func:`study_rollout`, the
    config's own rollout taken as requested only when it is not the default)."""
    requested = None if config.rollout == DEFAULT_ROLLOUT else config.rollout
    return replace(config, rollout=study_rollout(requested, out))


@contextmanager
def study_session(
    config: StudyConfig, out: str | Path, *, argv: list[str] | None = None, executor: Executor | None = None
) -> Iterator[tuple[dict[str, Any], dict[str, Any]]]:
    """Run (or resume) the study in ``out`` and yield ``(results, info)`` for ``jedp.report.write_report``.

    The session ends with the ``with`` block: its wall time in ``state.json`` includes what the caller does
    with the results (writing the report), while ``info["wall_s_total"]`` counts up to the last stage.
    """
    config = for_folder(config, out)
    with Study(Path(out), config.settings()) as study:  # holds the folder's lock: one writer at a time
        stages = build_grid(config)
        study.record_stages([s.key for s in stages])
        progress = Progress(sum(s.steps for s in stages), list(argv or sys.argv))
        try:
            outputs = (executor or LocalExecutor()).run(stages, StageRunner(study, progress))
        finally:
            progress.close()
        results = collect_results(stages, outputs)
        study.save()
        yield results, study_info(config, study.wall_s_total(), progress.argv, results.get("machines"))


def run_study(
    config: StudyConfig, out: str | Path, *, argv: list[str] | None = None, executor: Executor | None = None
) -> tuple[dict[str, Any], dict[str, Any]]:
    """``study_session`` for callers that only want the results."""
    with study_session(config, out, argv=argv, executor=executor) as (results, info):
        return results, info


def study_info(
    config: StudyConfig, wall_s_total: float, argv: list[str], machines: list[dict[str, Any]] | None = None
) -> dict[str, Any]:
    """What the report says about the study: settings, envs, conditions, machine, time, command.

    ``machine_info``: the machine writing the report; ``machines``: where the evaluations were made
    (``collect_results``), which may be several when a study resumed elsewhere or ran on a Ray cluster."""
    return {
        "budget": config.budget,
        "budget_steps": asdict(config.steps),
        "seeds": config.seeds,
        "methods": list(config.methods),
        "controllers": list(config.controllers),
        "train_env": config.train_env,
        "transfer_env": config.transfer_env,
        "conditions": {"table1": TABLE1.to_dict(), "table2": [c.to_dict() for c in TABLE2]},
        "machine": f"{platform.platform()}, {os.cpu_count()} CPUs, Python {platform.python_version()}",
        "machine_info": machine_info(),
        "machines": machines or [],
        "wall_s_total": wall_s_total,
        "command": " ".join(argv),
    }
