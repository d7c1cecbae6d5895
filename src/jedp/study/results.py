"""The study's results: stage outputs gathered per seed into the dict the report reads."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from jedp.runs.machine import tally_machines
from jedp.study.conditions import TABLE1, TABLE2
from jedp.study.grid import FINETUNED, ZERO_SHOT
from jedp.study.stages import EVALUATE, FINETUNE, TRAIN, Stage


def collect_results(stages: Sequence[Stage], outputs: Mapping[str, Any]) -> dict[str, Any]:
    """``{"seeds": [...]}``, one entry per seed with its run folders and evaluation metrics.

    Per seed: ``runs`` (method -> training run, ``vessel_<method>`` -> fine-tuned run), ``table1``
    (method -> metrics), ``table2`` (condition -> method -> metrics) and ``vessel`` (method -> zero-shot
    and fine-tuned metrics with their per-branch SR). ``machines``: where the evaluations were made
    (``jedp.runs.machine.tally_machines``). A controller (``StudyConfig.controllers``) sits beside
    the methods in ``table1``, ``table2`` and ``vessel`` (zero-shot only) and has no ``runs``.
    Each metrics dict carries the evaluation's ``per_target`` metrics too (for reading; the report's
    statistics use one value per seed, never the targets within a seed).
    """
    table2 = {c.key for c in TABLE2}
    seeds: dict[int, dict[str, Any]] = {}
    machines = []
    for stage in stages:
        per = seeds.setdefault(stage.seed, {"seed": stage.seed, "runs": {}, "table1": {}, "table2": {}, "vessel": {}})
        out, m = outputs[stage.key], stage.method
        if stage.kind == EVALUATE:
            machines.append(out.get("machine"))
        if stage.kind == TRAIN:
            per["runs"][m] = out
        elif stage.kind == FINETUNE:
            per["runs"][f"vessel_{m}"] = out
        elif stage.kind == EVALUATE and stage.condition == TABLE1.key:
            per["table1"][m] = _metrics(out)
        elif stage.kind == EVALUATE and stage.condition in table2:
            per["table2"].setdefault(stage.condition, {})[m] = _metrics(out)
        elif stage.kind == EVALUATE and stage.condition in (ZERO_SHOT, FINETUNED):
            entry = per["vessel"].setdefault(m, {})
            entry[stage.condition] = _metrics(out)
            entry[f"{stage.condition}_branch"] = out.get("per_branch")
        else:
            raise ValueError(f"stage {stage.key!r}: no place in the results for {stage.kind} / {stage.condition!r}")
    return {"seeds": [seeds[s] for s in sorted(seeds)], "machines": tally_machines(machines)}


def _metrics(out: Mapping[str, Any]) -> dict[str, Any]:
    """An evaluation's overall metrics, with its ``per_target`` metrics (``{}`` where it has none) beside them."""
    return {**out["overall"], "per_target": out.get("per_target") or {}}
