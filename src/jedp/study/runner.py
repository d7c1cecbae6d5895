"""``StageRunner``: runs one stage in this process, reusing what ``state.json`` records as done."""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from jedp.study.progress import Progress
from jedp.study.stages import EVALUATE, Stage
from jedp.study.state import Study


class StageRunner:
    """The ``StageFn`` of ``LocalExecutor``: training and evaluation stages into one report folder.

    A finished training or evaluation is reused; a half-done training resumes from its last checkpoint.
    Run folders go to ``DIR/runs``, evaluation JSONs to ``DIR/evals/KEY.json``.
    """

    def __init__(self, study: Study, progress: Progress) -> None:
        self.study = study
        self.progress = progress

    def __call__(self, stage: Stage, kwargs: Mapping[str, Any]) -> Any:
        if stage.kind == EVALUATE:
            return self.evaluate(stage.key, kwargs)
        return self.train(stage.key, kwargs)

    def train(self, key: str, kwargs: Mapping[str, Any]) -> str:
        """Train (or fine-tune) the ``TrainConfig(**kwargs)`` run; return its folder."""
        from jedp.runs import TrainConfig
        from jedp.train import train

        cfg = TrainConfig(out=str(self.study.out / "runs"), **kwargs)
        progress, runs = self.progress, self.study.state["runs"]
        if key in runs and (Path(runs[key]) / "config.yaml").exists():
            run = Path(runs[key])
            summary = run / "summary.json"
            done = json.loads(summary.read_text())["num_timesteps"] if summary.exists() else 0
            if done >= cfg.steps:
                progress.advance_steps(done)
                return str(run)
            progress.stage(f"resume {key}")
            return str(train(cfg, resume=run, progress_bar=False, argv=progress.argv, on_step=progress.advance_steps))
        progress.stage(f"train {key}")

        def announce(run_dir: Path) -> None:
            runs[key] = str(run_dir)
            self.study.save()

        run = train(cfg, progress_bar=False, argv=progress.argv, on_start=announce, on_step=progress.advance_steps)
        return str(run)

    def evaluate(self, key: str, kwargs: Mapping[str, Any]) -> dict[str, Any]:
        """``evaluate_run(**kwargs)`` into ``evals/KEY.json``; return its result."""
        from jedp.evaluate.evaluate import evaluate_run

        evals = self.study.state["evals"]
        if key in evals and Path(evals[key]).exists():
            self.progress.advance_steps(kwargs["total_steps"])
            return json.loads(Path(evals[key]).read_text())
        self.progress.stage(f"evaluate {key}")
        out = self.study.out / "evals" / f"{key}.json"
        res = evaluate_run(out=out, progress=False, on_step=self.progress.advance_steps, **kwargs)
        evals[key] = str(out)
        self.study.save()
        return res
