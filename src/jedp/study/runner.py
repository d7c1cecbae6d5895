"""``StageRunner``: runs one stage in this process, reusing what ``state.json`` records as done."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any, Protocol

from jedp.runs.folder import read_json, read_summary
from jedp.study.cost import StageCost, measured
from jedp.study.stages import EVALUATE, Stage
from jedp.study.state import Study


class StepCounter(Protocol):
    """What a ``StageRunner`` reports to: ``jedp.study.progress.Progress``, or a remote task's stand-in."""

    argv: list[str]
    """The command line that run folders record."""

    def stage(self, name: str) -> None: ...

    def advance_steps(self, n: int = 1) -> None: ...


class StageRunner:
    """The ``StageFn`` of ``LocalExecutor``: training and evaluation stages into one report folder.

    A finished training or evaluation is reused; a half-done training resumes from its last checkpoint.
    Run folders go to ``DIR/runs``, evaluation JSONs to ``DIR/evals/KEY.json``. The book-keeping methods
    (``finished``, ``run_folder``, ``record_run``, ``record_eval``) are also what a distributed executor's
    driver uses, so both executors decide "done" and "resumable" in the same way.
    """

    def __init__(self, study: Study, progress: StepCounter) -> None:
        self.study = study
        self.progress = progress

    def __call__(self, stage: Stage, kwargs: Mapping[str, Any]) -> Any:
        done = self.finished(stage)
        if done is not None:
            return done
        with measured() as cost:
            output = self.evaluate(stage.key, kwargs) if stage.kind == EVALUATE else self.train(stage.key, kwargs)
        self.record_cost(stage.key, cost)
        return output

    # ------------------------------------------------------------------------------------------ book-keeping
    def run_folder(self, key: str) -> Path | None:
        """The run folder ``state.json`` records for training stage ``key``, if it is one (has config.yaml)."""
        run = self.study.state["runs"].get(key)
        return Path(run) if run is not None and (Path(run) / "config.yaml").exists() else None

    def finished(self, stage: Stage) -> Any | None:
        """The output of ``stage`` if ``state.json`` records it as done (its steps go on the bar), else None."""
        if stage.kind == EVALUATE:
            path = self.study.state["evals"].get(stage.key)
            if path is None or not Path(path).exists():
                return None
            self.progress.advance_steps(stage.params["total_steps"])
            return read_json(path, "evaluation")
        run = self.run_folder(stage.key)
        done = steps_done(run) if run is not None else 0
        if run is None or done < stage.params["steps"]:
            return None
        self.progress.advance_steps(done)
        return str(run)

    def record_run(self, key: str, run_dir: str | Path) -> None:
        """Note ``run_dir`` as stage ``key``'s run folder (done or not: a rerun resumes it)."""
        self.study.state["runs"][key] = str(run_dir)
        self.study.save()

    def record_eval(self, key: str, path: str | Path) -> None:
        """Note ``path`` as evaluation ``key``'s finished JSON."""
        self.study.state["evals"][key] = str(path)
        self.study.save()

    def record_cost(self, key: str, cost: StageCost | Mapping[str, Any]) -> None:
        """Note what stage ``key`` cost (``jedp.study.cost``) in the session that finished it."""
        self.study.state["cost"][key] = cost.as_dict() if isinstance(cost, StageCost) else dict(cost)
        self.study.save()

    def eval_path(self, key: str) -> Path:
        """Where evaluation ``key``'s JSON goes."""
        return self.study.out / "evals" / f"{key}.json"

    # ------------------------------------------------------------------------------------------ running
    def train(self, key: str, kwargs: Mapping[str, Any]) -> str:
        """Train (or fine-tune) the ``TrainConfig(**kwargs)`` run, resuming a half-done one; return its folder."""
        from jedp.runs import TrainConfig
        from jedp.train import train

        cfg = TrainConfig(out=str(self.study.out / "runs"), **kwargs)
        progress = self.progress
        run = self.run_folder(key)
        if run is not None:
            progress.stage(f"resume {key}")
            return str(train(cfg, resume=run, progress_bar=False, argv=progress.argv, on_step=progress.advance_steps))
        progress.stage(f"train {key}")
        run = train(
            cfg,
            progress_bar=False,
            argv=progress.argv,
            on_start=lambda run_dir: self.record_run(key, run_dir),
            on_step=progress.advance_steps,
        )
        return str(run)

    def evaluate(self, key: str, kwargs: Mapping[str, Any]) -> dict[str, Any]:
        """``evaluate_run(**kwargs)`` (or, with a ``controller`` argument, ``evaluate_controller``) into
        ``evals/KEY.json``; return its result."""
        from jedp.evaluate.evaluate import evaluate_controller, evaluate_run

        self.progress.stage(f"evaluate {key}")
        out = self.eval_path(key)
        common = {"out": out, "progress": False, "on_step": self.progress.advance_steps}
        kwargs = dict(kwargs)
        if "controller" in kwargs:
            res = evaluate_controller(kwargs.pop("controller"), **common, **kwargs)
        else:
            res = evaluate_run(**common, **kwargs)
        self.record_eval(key, out)
        return res


def steps_done(run: Path) -> int:
    """Env steps a run folder's finished session recorded (0 while it has no summary)."""
    return int(read_summary(run).get("num_timesteps", 0))
