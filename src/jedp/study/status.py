"""``jedp status DIR``: what a study folder holds, read without touching it (a driver may be running on it).

Every stage of the folder's grid is done, part-done (a training at its last checkpoint) or not started;
finished evaluations show their SR. This is the per-seed table a long study is watched with, from
``state.json`` and the files it names, so nobody has to copy numbers out of JSON by hand.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from jedp.runs.folder import latest_checkpoint, read_json
from jedp.runs.machine import machine_info, machine_line, tally_machines, tally_text
from jedp.study.conditions import TABLE1, TABLE2
from jedp.study.config import StudyConfig
from jedp.study.grid import FINETUNED, ZERO_SHOT, build_grid
from jedp.study.runner import steps_done
from jedp.study.stages import EVALUATE, FINETUNE, TRAIN, Stage
from jedp.study.state import STUDY_GRID, read_state_file

DONE, PARTIAL, PENDING = "done", "partial", "pending"

#: The per-seed table's columns: (heading, stage kind, evaluation condition).
COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("training", TRAIN, ""),
    ("Table I", EVALUATE, TABLE1.key),
    *(("Table II " + c.key.replace("_", " "), EVALUATE, c.key) for c in TABLE2),
    ("transfer zero-shot", EVALUATE, ZERO_SHOT),
    ("fine-tune", FINETUNE, ""),
    ("fine-tuned", EVALUATE, FINETUNED),
)


@dataclass(frozen=True)
class StageState:
    """Where one stage stands in the folder."""

    stage: Stage
    state: str
    """``DONE``, ``PARTIAL`` (a training with a checkpoint) or ``PENDING``."""
    steps_done: int = 0
    """Env steps done: a finished stage's own count, a part-done training's last checkpoint, else 0."""
    sr: float | None = None
    """A finished evaluation's success rate [%]."""

    def cell(self) -> str:
        if self.stage.kind == EVALUATE:
            return f"{self.sr:.1f}" if self.state == DONE and self.sr is not None else "·"
        if self.state == DONE:
            return "done"
        if self.state == PARTIAL:
            return f"{self.steps_done:,} / {self.stage.steps:,}"
        return "·"


def read_state(out: str | Path) -> dict[str, Any]:
    """``DIR/state.json``, read only; a clear error when ``out`` holds no study."""
    path = Path(out) / "state.json"
    if not path.exists():
        raise ValueError(f"{out}: holds no study (no state.json); give a jedp reproduce --out folder")
    return read_state_file(path)


@dataclass(frozen=True)
class Grid:
    """One grid written into a study folder: ``jedp reproduce``'s (``study``) or another writer's."""

    name: str
    settings: dict[str, Any]
    sessions: tuple[str, ...]
    stages: tuple[str, ...] = ()
    """The stage keys the grid's writer ran (none recorded: the study grid of its settings)."""


def grids_of(state: dict[str, Any]) -> list[Grid]:
    """The grids ``state.json`` records, the study's first; a folder from before grids were recorded has one,
    the last writer's settings over every session."""
    recorded = state.get("grids") or {}
    if not recorded:
        if not state.get("settings"):
            return []
        return [Grid("last writer", state["settings"], tuple(state.get("timing", {})))]
    grids = [
        Grid(n, g["settings"], tuple(g.get("sessions", ())), tuple(g.get("stages", ()))) for n, g in recorded.items()
    ]
    return sorted(grids, key=lambda g: g.name != STUDY_GRID)


def config_of(state: dict[str, Any], seeds: int | None = None, names: Sequence[str] | None = None) -> StudyConfig:
    """The study a folder's settings describe (the study grid's, else the last writer's), optionally for other
    seeds or methods and controllers."""
    from jedp.controllers import CONTROLLERS

    grids = grids_of(state)
    if not grids:
        raise ValueError("state.json has no settings")
    config = StudyConfig.from_settings(grids[0].settings)
    if seeds:
        config = replace(config, seeds=seeds)
    if names:
        # A study needs a method, so naming controllers only keeps the folder's methods (the rows shown are
        # still only the named ones: ``status_markdown(rows=...)``).
        methods = tuple(n for n in names if n not in CONTROLLERS) or config.methods
        config = replace(config, methods=methods, controllers=tuple(n for n in names if n in CONTROLLERS))
    return config


def _located(out: Path, recorded: str, fallback: Path) -> Path:
    """A recorded path (relative to where the study ran), or the same file inside ``out`` when run elsewhere."""
    path = Path(recorded)
    return path if path.exists() else fallback


def stage_state(out: Path, state: dict[str, Any], stage: Stage) -> StageState:
    """Where ``stage`` stands, by the same rules ``StageRunner.finished`` uses to reuse work."""
    if stage.kind == EVALUATE:
        recorded = state.get("evals", {}).get(stage.key)
        if recorded is None:
            return StageState(stage, PENDING)
        path = _located(out, recorded, out / "evals" / f"{stage.key}.json")
        if not path.exists():
            return StageState(stage, PENDING)
        overall = read_json(path, "evaluation").get("overall", {})
        return StageState(stage, DONE, stage.steps, overall.get("SR"))
    recorded = state.get("runs", {}).get(stage.key)
    if recorded is None:
        return StageState(stage, PENDING)
    run = _located(out, recorded, out / "runs" / Path(recorded).name)
    done = steps_done(run)
    if done >= int(stage.params["steps"]):
        return StageState(stage, DONE, done)
    checkpoint = latest_checkpoint(run)
    if checkpoint is not None:
        return StageState(stage, PARTIAL, int(checkpoint[1]["num_timesteps"]))
    return StageState(stage, PENDING)


def study_status(out: str | Path, config: StudyConfig | None = None) -> list[StageState]:
    """Every stage of ``config``'s grid (default: the folder's own settings) with where it stands."""
    out = Path(out)
    state = read_state(out)
    return _stage_states(out, state, config or config_of(state))


def _stage_states(out: Path, state: dict[str, Any], config: StudyConfig) -> list[StageState]:
    return [stage_state(out, state, s) for s in build_grid(config)]


def status_markdown(out: str | Path, config: StudyConfig | None = None, rows: Sequence[str] | None = None) -> str:
    """A summary line, then one table per seed: a row per method or controller (``rows``: only these), a column
    per stage. The summary counts every stage of ``config``."""
    out = Path(out)
    state = read_state(out)
    config = config or config_of(state)
    states = _stage_states(out, state, config)
    lines = [
        f"# {out}: {config.budget} budget, {config.seeds} seed(s), {config.train_env} -> {config.transfer_env}",
        "",
        f"Shown: {_progress(states)}.",
        *grid_lines(out, state),
        "",
        "Evaluations show SR [%]; a part-done training its last checkpoint; · is not done yet.",
    ]
    by_cell = {(s.stage.seed, s.stage.method, s.stage.kind, s.stage.condition): s for s in states}
    rows = list(rows) if rows else [*config.methods, *config.controllers]
    for seed in range(config.seeds):
        lines += ["", f"## seed {seed}", "", "| | " + " | ".join(h for h, _, _ in COLUMNS) + " |"]
        lines.append("|---" * (len(COLUMNS) + 1) + "|")
        for name in rows:
            cells = [by_cell.get((seed, name, kind, cond)) for _, kind, cond in COLUMNS]
            lines.append(f"| {name} | " + " | ".join(c.cell() if c else "–" for c in cells) + " |")
    lines += cost_lines([s.stage for s in states], state.get("cost", {}))
    return "\n".join(lines) + "\n"


def _finished(out: Path, state: dict[str, Any], key: str) -> bool:
    """Whether stage ``key`` is finished: its evaluation's JSON exists, or its run folder has a summary (written
    when a training completes)."""
    if key in state.get("evals", {}):
        return _located(out, state["evals"][key], out / "evals" / f"{key}.json").exists()
    run = state.get("runs", {}).get(key)
    return run is not None and (_located(out, run, out / "runs" / Path(run).name) / "summary.json").exists()


def _progress(states: Sequence[StageState]) -> str:
    counts = Counter(s.state for s in states)
    total = sum(s.stage.steps for s in states)
    done = sum(min(s.steps_done, s.stage.steps) for s in states)
    return (
        f"{counts[DONE]} of {len(states)} stages done, {counts[PARTIAL]} part-done; "
        f"{done:,} of {total:,} env steps ({100 * done / max(total, 1):.0f} %)"
    )


def _grid_text(config: StudyConfig) -> str:
    rows = " ".join(config.methods) + (f" + controllers {' '.join(config.controllers)}" if config.controllers else "")
    return f"{config.budget} budget, {config.seeds} seed(s), {rows}"


def grid_lines(out: Path, state: dict[str, Any]) -> list[str]:
    """A line per grid the folder holds (its settings, completion and its own sessions' time), then what the
    folder's report (``results.json``) was written for, so the two can be set side by side."""
    timing = state.get("timing", {})
    lines = ["", "Grids in this folder (a session that ran two grids counts in both):"]
    for grid in grids_of(state):
        config = StudyConfig.from_settings(grid.settings)
        minutes = sum(timing.get(k, 0.0) for k in grid.sessions) / 60
        if grid.stages:
            done = sum(_finished(out, state, key) for key in grid.stages)
            progress = f"{done} of {len(grid.stages)} stages done"
        else:
            progress = _progress(_stage_states(out, state, config))
        lines.append(
            f"- `{grid.name}`: {_grid_text(config)}: {progress}; "
            f"{minutes:.1f} min of study time over {len(grid.sessions)} session(s)."
        )
    lines.append(f"- This machine: {machine_line(machine_info())}.")
    lines.append(f"- Evaluations made on: {tally_text(_eval_machines(out, state))}")
    results = out / "results.json"
    if results.exists():
        info = read_json(results, "study results").get("info", {})
        controllers = f" + controllers {' '.join(info['controllers'])}" if info.get("controllers") else ""
        lines.append(
            f"- report.md: written for {info.get('budget')} budget, {info.get('seeds')} seed(s), "
            f"{' '.join(info.get('methods', []))}{controllers}, at {info.get('wall_s_total', 0) / 60:.1f} min of "
            "study time (to its last stage)."
        )
    return lines


def _eval_machines(out: Path, state: dict[str, Any]) -> list[dict[str, Any]]:
    """Where the folder's finished evaluations were made (their JSONs' ``machine`` records)."""
    records = []
    for key, recorded in state.get("evals", {}).items():
        path = _located(out, recorded, out / "evals" / f"{key}.json")
        if path.exists():
            records.append(read_json(path, "evaluation").get("machine"))
    return tally_machines(records)


def cost_lines(stages: Sequence[Stage], costs: dict[str, dict[str, Any]]) -> list[str]:
    """The cost section: a row per stage with a recorded cost (``jedp.study.cost``), then the CPU work in all
    and the least time any schedule needs for it on the CPUs it ran on. Empty when no stage has a cost."""
    measured = [(s, costs[s.key]) for s in stages if s.key in costs]
    if not measured:
        return []
    lines = [
        "",
        "## cost",
        "",
        "Per stage, in the session that finished it: wall time, CPU time (its process and its env worker",
        "processes) and CPU per env step. Stages that share the cores take longer; their CPU time does not.",
        "",
        "| stage | steps | wall [min] | CPU [core-min] | CPU / wall | CPU per step [ms] |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for stage, c in measured:
        wall, cpu = float(c["wall_s"]), float(c["cpu_s"])
        lines.append(
            f"| {stage.key} | {stage.steps:,} | {wall / 60:.1f} | {cpu / 60:.1f} | {cpu / max(wall, 1e-9):.2f} | "
            f"{1e3 * cpu / max(stage.steps, 1):.1f} |"
        )
    work = sum(float(c["cpu_s"]) for _, c in measured) / 60
    cpus = max(int(c.get("cpus") or 1) for _, c in measured)
    lines += [
        "",
        f"CPU work of these {len(measured)} stages: **{work:.1f} core-min**; on {cpus} CPU(s) no schedule runs "
        f"them in under {work / cpus:.1f} min.",
    ]
    return lines
