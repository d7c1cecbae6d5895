"""``jedp reproduce``: the whole study in one command, resumable, into a self-contained report folder.

Stages (for every seed): train PPO-RL and JEDP-RL in the stomach; Table I (targetlist_B, training
environment); Table II (doubled peristalsis with altered tissue, robot E = 10000, E = 25000); vessel
zero-shot; vessel fine-tuning and re-evaluation; then figures, videos and ``report.md``.

Everything a stage produces is recorded in ``DIR/state.json`` as soon as it exists, so an interrupted
``reproduce`` reuses finished runs and evaluations and resumes a half-done training from its checkpoint.
"""

from __future__ import annotations

import json
import math
import os
import platform
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from jedp.report.study_report import METHODS
from jedp.train.runner import TrainConfig


@dataclass(frozen=True)
class Budget:
    """Step counts of one study budget."""

    train_steps: int
    """Environment steps of each stomach training run (paper: up to ~1.2M)."""
    finetune_steps: int
    """Environment steps of each vessel fine-tuning run."""
    eval_steps: int
    """Length of each evaluation's data-acquisition sequence (paper: 10,000)."""
    checkpoint_every: int
    """Environment steps between training checkpoints."""
    video_steps: int
    """Largest number of steps in each video episode."""
    video_size: tuple[int, int]
    """Video frame (height, width)."""


BUDGETS = {
    "smoke": Budget(2048, 1024, 300, 1024, 25, (240, 320)),
    "quick": Budget(80_000, 40_000, 10_000, 20_000, 100, (360, 480)),
    "paper": Budget(1_500_000, 300_000, 10_000, 50_000, 150, (480, 640)),
}
STOMACH, VESSEL = "JEDP/Stomach-v0", "JEDP/Vessel-v0"
#: Table II conditions (evaluated on targetlist_B). "Altered tissue": stomach wall at half its stiffness.
TABLE2 = {
    "peristalsis_x2_altered_tissue": {"peristalsis_scale": 2.0, "tissue_young_modulus": 1500.0},
    "robot_E_10000": {"young_modulus": 10000.0},
    "robot_E_25000": {"young_modulus": 25000.0},
}


class Study:
    """Book-keeping of one report folder: what is done, where it is."""

    def __init__(self, out: Path, budget: str, seeds: int) -> None:
        if out.exists() and not out.is_dir():
            raise ValueError(f"--out {out} is a file, not a folder")
        self.out = out
        self.out.mkdir(parents=True, exist_ok=True)
        self.state_path = out / "state.json"
        self._t0 = time.time()
        self._session = f"session_{int(self._t0)}_{os.getpid()}"
        self.state: dict[str, Any] = json.loads(self.state_path.read_text()) if self.state_path.exists() else {}
        prev = self.state.get("settings")
        settings = {"budget": budget, "seeds": seeds}
        if prev and prev != settings:
            raise ValueError(
                f"{out} holds a study with {prev}; use another --out for {settings} (or delete state.json)"
            )
        self.state["settings"] = settings
        self.state.setdefault("runs", {})
        self.state.setdefault("evals", {})
        self.state.setdefault("timing", {})
        self.save()

    def save(self) -> None:
        # Every save (one per finished stage) keeps this session's wall time, so a killed session still counts.
        self.state["timing"][self._session] = round(time.time() - self._t0, 1)
        tmp = self.state_path.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(self.state, indent=1))
        os.replace(tmp, self.state_path)


def _train_stage(study: Study, key: str, cfg: TrainConfig, progress) -> Path:
    from jedp.train.runner import train

    runs = study.state["runs"]
    if key in runs and (Path(runs[key]) / "config.yaml").exists():
        run = Path(runs[key])
        summary = run / "summary.json"
        done = json.loads(summary.read_text())["num_timesteps"] if summary.exists() else 0
        if done >= cfg.steps:
            progress.advance_steps(done)
            return run
        progress.stage(f"resume {key}")
        return train(cfg, resume=run, progress_bar=False, argv=progress.argv, on_step=progress.advance_steps)
    progress.stage(f"train {key}")

    def announce(run_dir: Path) -> None:
        runs[key] = str(run_dir)
        study.save()

    return train(cfg, progress_bar=False, argv=progress.argv, on_start=announce, on_step=progress.advance_steps)


def _eval_stage(study: Study, key: str, run: Path, progress, **kwargs) -> dict:
    from jedp.evaluate.evaluate import evaluate_run

    evals = study.state["evals"]
    if key in evals and Path(evals[key]).exists():
        progress.advance_steps(kwargs["total_steps"])
        return json.loads(Path(evals[key]).read_text())
    progress.stage(f"evaluate {key}")
    out = study.out / "evals" / f"{key}.json"
    res = evaluate_run(run, out=out, progress=False, on_step=progress.advance_steps, **kwargs)
    evals[key] = str(out)
    study.save()
    return res


def _steps_trained(env_id: str, steps: int, n_envs: int) -> int:
    """PPO stops after the rollout that reaches ``steps``: the env steps a run of ``steps`` really takes."""
    from jedp.train.hyperparams import load_hyperparams

    rollout = int(load_hyperparams(env_id)["ppo"].get("n_steps", 2048)) * n_envs
    return math.ceil(steps / rollout) * rollout


#: Fault injection for the kill-and-rerun tests: the process SIGKILLs itself once the study's progress
#: passes this many env steps (counted over all sessions, as the bar counts them).
KILL_AT_STEP_ENV = "JEDP_TEST_KILL_AT_STEP"


class Progress:
    """One bar over all planned environment steps, labelled with the current stage, with ETA."""

    def __init__(self, total: int, argv: list[str]) -> None:
        from tqdm import tqdm

        self.bar = tqdm(total=total, unit="step", dynamic_ncols=True, smoothing=0.05)
        self.argv = argv
        kill_at = os.environ.get(KILL_AT_STEP_ENV)
        self._kill_at = int(kill_at) if kill_at else None

    def stage(self, name: str) -> None:
        self.bar.set_description(name[:48])

    def advance_steps(self, n: int = 1) -> None:
        self.bar.update(n)
        if self._kill_at is not None and self.bar.n >= self._kill_at:
            import signal

            self.bar.refresh()
            os.kill(os.getpid(), signal.SIGKILL)

    def close(self) -> None:
        self.bar.close()


def reproduce(budget: str = "quick", seeds: int = 1, out: Path = Path("reports/study"), argv=None) -> Path:
    """Run the study; return the report folder."""
    import sys

    from jedp.report.study_report import write_report

    if budget not in BUDGETS:
        raise ValueError(f"budget must be one of {sorted(BUDGETS)}, got {budget!r}")
    if seeds < 1:
        raise ValueError(f"seeds must be >= 1, got {seeds}")
    b = BUDGETS[budget]
    out = Path(out)
    study = Study(out, budget, seeds)
    n_eval = 2 * (1 + len(TABLE2) + 2)  # Table I, Table II, vessel zero-shot and fine-tuned
    n_envs = os.cpu_count() or 1
    trained = _steps_trained(STOMACH, b.train_steps, n_envs) + _steps_trained(VESSEL, b.finetune_steps, n_envs)
    total = seeds * (2 * trained + n_eval * b.eval_steps)
    progress = Progress(total, argv or sys.argv)
    t0 = time.time()
    runs_dir = out / "runs"

    def run_cfg(method: str, seed: int, **kw: Any) -> TrainConfig:
        return TrainConfig(
            method=method, seed=seed, n_envs=n_envs, out=str(runs_dir), checkpoint_every=b.checkpoint_every, **kw
        )

    results: dict[str, Any] = {"seeds": []}
    try:
        for seed in range(seeds):
            per: dict[str, Any] = {"seed": seed, "runs": {}, "table1": {}, "table2": {}, "vessel": {}}

            for m in METHODS:
                cfg = run_cfg(m, seed, env_id=STOMACH, steps=b.train_steps)
                per["runs"][m] = str(_train_stage(study, f"stomach_{m}_s{seed}", cfg, progress))
            for m in METHODS:
                run = Path(per["runs"][m])
                common = {"total_steps": b.eval_steps, "seed": 1000 + seed}
                per["table1"][m] = _eval_stage(
                    study, f"table1_{m}_s{seed}", run, progress, env_id=STOMACH, target_list="B", **common
                )["overall"]
                for cond, kw in TABLE2.items():
                    res = _eval_stage(
                        study,
                        f"table2_{cond}_{m}_s{seed}",
                        run,
                        progress,
                        env_id=STOMACH,
                        target_list="B",
                        **kw,
                        **common,
                    )
                    per["table2"].setdefault(cond, {})[m] = res["overall"]
                zs = _eval_stage(
                    study, f"vessel_zeroshot_{m}_s{seed}", run, progress, env_id=VESSEL, target_list="B", **common
                )
                ft_cfg = run_cfg(
                    m,
                    seed,
                    env_id=VESSEL,
                    steps=b.finetune_steps,
                    env_kwargs={"target_list": "A"},
                    finetune_from=str(run),
                )
                ft_run = _train_stage(study, f"vessel_finetune_{m}_s{seed}", ft_cfg, progress)
                per["runs"][f"vessel_{m}"] = str(ft_run)
                ft = _eval_stage(
                    study, f"vessel_finetuned_{m}_s{seed}", ft_run, progress, env_id=VESSEL, target_list="B", **common
                )
                per["vessel"][m] = {
                    "zero_shot": zs["overall"],
                    "zero_shot_branch": zs.get("per_branch"),
                    "finetuned": ft["overall"],
                    "finetuned_branch": ft.get("per_branch"),
                }
            results["seeds"].append(per)
        progress.stage("figures, videos and report")
        study.save()
        info = {
            "budget": budget,
            "budget_steps": asdict(b),
            "seeds": seeds,
            "machine": f"{platform.platform()}, {os.cpu_count()} CPUs, Python {platform.python_version()}",
            "wall_s_total": round(sum(study.state["timing"].values()), 1),
            "command": " ".join(progress.argv),
        }
        write_report(out, results, info, video_steps=b.video_steps, video_size=b.video_size)
    finally:
        study.save()
        progress.close()
    print(f"report written to {out / 'report.md'} ({time.time() - t0:.0f} s this session)")
    return out
