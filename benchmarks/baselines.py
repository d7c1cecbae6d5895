"""Every baseline beside JEDP-RL, in the training anatomy's Table I and Table II conditions.

Rows, each evaluated on the study's 10,000-step targetlist_B sequence (the budget's ``eval_steps``):

* every registered non-learning controller (``jedp.controllers``): deterministic given the sequence's seed,
  so one evaluation per condition;
* the learners (PPO-RL, JEDP-RL, ``recurrent-ppo``, ``framestack-ppo``, ``jedp-adaptive``) with ``--seeds``
  training seeds each (95 % CIs over seeds: ``jedp.report.stats.cell``);
* the other JEDP ablations with one seed: the registered ``jedp-drift``, ``ppo-absolute``, ``jedp-absolute``,
  and JEDP-RL with oracle snapshot probes and with the tip rows of J only (``jedp train --jacobian-mode
  snapshot`` / ``--features tip``, which are settings rather than methods).

The learners and registered ablations train through the study's own stages in ``--study`` (a report folder of
``jedp reproduce``), so the trainings and evaluations are the study's: a later ``jedp reproduce --methods ...
--seeds N --out STUDY`` reuses them and adds the transfer-anatomy stages. Everything resumes: rerun the
same command after an interruption.

    python benchmarks/baselines.py --budget quick --seeds 3 --study reports/study_v1 \\
        --out benchmarks/results/baselines.md
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import jedp
from jedp.controllers import CONTROLLERS
from jedp.evaluate.evaluate import evaluate_controller
from jedp.methods import get_method
from jedp.report.stats import cell
from jedp.runs.config import default_jacobian_settings
from jedp.study import (
    ANATOMY_SETS,
    TABLE1,
    TABLE2,
    LocalExecutor,
    Progress,
    RayExecutor,
    Study,
    StudyConfig,
    build_grid,
)
from jedp.study.executor import Executor
from jedp.study.grid import EVAL_SEED_OFFSET, EVAL_TARGETS, condition_eval_key, evaluation_stage, steps_trained
from jedp.study.runner import StageRunner
from jedp.study.stages import EVALUATE, TRAIN, Stage

LEARNERS = ("ppo", "jedp", "recurrent-ppo", "framestack-ppo", "jedp-adaptive")
"""Trained with ``--seeds`` seeds."""
ABLATION_METHODS = ("jedp-drift", "ppo-absolute", "jedp-absolute")
"""Registered ablations, one seed."""
SETTING_ABLATIONS = {"jedp-snapshot": {"mode": "snapshot"}, "jedp-tip": {"features": "tip"}}
"""JEDP-RL with other method settings (``TrainConfig.jacobian``), one seed: row name -> settings."""
CONDITIONS = (TABLE1, *TABLE2)
METRICS = (("SR", "SR [%]", 1), ("AE", "AE [mm]", 2), ("NS", "NS", 1), ("TL_decision", "TL per decision [mm]", 1))


def stomach_stages(config: StudyConfig) -> list[Stage]:
    """The study's trainings and training-anatomy evaluations (Table I and II), without the transfer anatomy."""
    conditions = {c.key for c in CONDITIONS}
    return [s for s in build_grid(config) if s.kind == TRAIN or s.condition in conditions]


def setting_ablation_stages(config: StudyConfig, names: Sequence[str]) -> list[Stage]:
    """JEDP-RL with each named entry of ``SETTING_ABLATIONS`` (seed 0), as a training and its Table I/II
    evaluations: stages like the study's own, so the study's runner trains, resumes and reuses them."""
    b = config.steps
    stages = []
    for name in names:
        key = f"ablation_{name}_s0"
        params = {
            "method": "jedp",
            "env_id": config.train_env,
            "steps": b.train_steps,
            "n_envs": config.n_envs,
            "checkpoint_every": b.checkpoint_every,
            "seed": 0,
            "jacobian": {**default_jacobian_settings(), **SETTING_ABLATIONS[name]},
        }
        trained = steps_trained(config.train_env, b.train_steps, config.n_envs)
        stages.append(Stage(TRAIN, key, params, steps=trained, method=name, seed=0))
        for c in CONDITIONS:
            ev = evaluation_stage(
                condition_eval_key(c.key, name, 0), key, config.train_env, c.key, name, 0, b.eval_steps, **c.env_kwargs
            )
            stages.append(ev)
    return stages


def run_stages(
    stages: list[Stage], config: StudyConfig, study_dir: Path, argv: list[str], executor: Executor | None = None
) -> dict[str, Any]:
    """Run (or reuse) ``stages`` in the study folder ``study_dir`` with ``executor`` (default: local, in order);
    return the evaluation results by stage key."""
    study = Study(study_dir, config.settings())
    progress = Progress(sum(s.steps for s in stages), argv)
    try:
        outputs = (executor or LocalExecutor()).run(stages, StageRunner(study, progress))
    finally:
        progress.close()
        study.save()
    return {s.key: outputs[s.key] for s in stages if s.kind == EVALUATE}


def cached(path: Path, compute) -> dict[str, Any]:
    """The JSON at ``path``, computed (and written there by ``compute``) when it does not exist yet."""
    if path.exists():
        return json.loads(path.read_text())
    return compute(path)


def evaluate_controllers(names: Sequence[str], env_id: str, eval_steps: int, out: Path) -> dict[str, list[dict]]:
    """Each controller in each condition (one deterministic sequence): name -> [overall metrics per condition]."""
    rows = {}
    for name in names:
        rows[name] = []
        for cond in CONDITIONS:
            res = cached(
                out / f"controller_{name}_{cond.key}.json",
                lambda path, name=name, cond=cond: evaluate_controller(
                    name,
                    env_id=env_id,
                    target_list=EVAL_TARGETS,
                    total_steps=eval_steps,
                    seed=EVAL_SEED_OFFSET,
                    out=path,
                    progress=True,
                    **cond.env_kwargs,
                ),
            )
            rows[name].append([res["overall"]])
    return rows


def study_rows(evals: dict[str, Any], methods: Sequence[str], seeds: int) -> dict[str, list[list[dict]]]:
    """method -> per condition, the overall metrics of each seed."""
    return {
        m: [[evals[condition_eval_key(c.key, m, s)]["overall"] for s in range(seeds)] for c in CONDITIONS]
        for m in methods
    }


def label(name: str) -> str:
    if name in CONTROLLERS:
        return f"controller `{name}`"
    if name in SETTING_ABLATIONS:
        return f"JEDP-RL, {', '.join(f'{k}={v}' for k, v in SETTING_ABLATIONS[name].items())}"
    return f"{get_method(name).label} (`{name}`)"


def render(rows: dict[str, list[list[dict]]], header: str) -> str:
    """One table per condition: a row per decision-maker, mean [95 % CI] over its seeds."""
    out = [header]
    for i, cond in enumerate(CONDITIONS):
        out += ["", f"## {cond.key}: {cond.title}", ""]
        out.append(
            "| decision-maker | seeds | " + " | ".join(t for _, t, _ in METRICS) + " | probed decisions | TL [mm] |"
        )
        out.append("|---|---:|" + "---:|" * (len(METRICS) + 2))
        for name, per_cond in rows.items():
            runs = per_cond[i]
            cells = [cell([r.get(k, float("nan")) for r in runs], d) for k, _, d in METRICS]
            probe = cell([100 * r.get("probe_share", float("nan")) for r in runs], 0)
            probe = "n/a" if probe == "n/a" else f"{probe} %"
            tl = cell([r.get("TL", float("nan")) for r in runs], 1)
            out.append(f"| {label(name)} | {len(runs)} | " + " | ".join(cells) + f" | {probe} | {tl} |")
    return "\n".join(out) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--budget", default="quick", help="study budget (jedp.study.BUDGETS)")
    ap.add_argument("--seeds", type=int, default=3, help="training seeds of each learner (>= 3 for CIs)")
    ap.add_argument("--anatomies", default="v1", choices=sorted(ANATOMY_SETS))
    ap.add_argument("--study", default="reports/study_v1", help="the study folder the trainings live in")
    ap.add_argument("--learners", nargs="+", default=list(LEARNERS))
    ap.add_argument("--ablations", nargs="*", default=list(ABLATION_METHODS))
    ap.add_argument("--setting-ablations", nargs="*", default=list(SETTING_ABLATIONS), choices=list(SETTING_ABLATIONS))
    ap.add_argument("--controllers", nargs="*", default=list(CONTROLLERS))
    ap.add_argument(
        "--n-envs", type=int, default=2, help="envs per training (pinned: results must not depend on the machine)"
    )
    ap.add_argument(
        "--executor",
        choices=["local", "ray"],
        default="local",
        help="as jedp reproduce's: local runs the stages one after another here; ray runs each as a Ray task "
        "(independent trainings and evaluations side by side; the jedp[ray] extra)",
    )
    ap.add_argument("--address", default=None, help="with --executor ray: the cluster to join, e.g. HEAD:6379")
    ap.add_argument("--out", default="benchmarks/results/baselines.md")
    args = ap.parse_args(argv)
    if args.address is not None and args.executor != "ray":
        ap.error("--address is for --executor ray")
    executor = RayExecutor(address=args.address) if args.executor == "ray" else LocalExecutor()
    cmd = ["python", "benchmarks/baselines.py", *(sys.argv[1:] if argv is None else argv)]
    t0 = time.time()
    train_env, transfer_env = ANATOMY_SETS[args.anatomies]
    study_dir = Path(args.study)

    def config(methods: Sequence[str], seeds: int) -> StudyConfig:
        return StudyConfig(args.budget, seeds, tuple(methods), train_env, transfer_env, n_envs=args.n_envs)

    learners = config(args.learners, args.seeds)
    rows = evaluate_controllers(args.controllers, train_env, learners.steps.eval_steps, study_dir / "controllers")
    # Every learner's and ablation's stages in one executor run, so that Ray can put them side by side.
    groups = [(learners, args.learners, stomach_stages(learners))]
    if args.ablations:
        ablations = config(args.ablations, 1)
        groups.append((ablations, args.ablations, stomach_stages(ablations)))
    if args.setting_ablations:
        jedp_only = config(["jedp"], 1)
        groups.append((jedp_only, args.setting_ablations, setting_ablation_stages(jedp_only, args.setting_ablations)))
    stages = list({s.key: s for _, _, group in groups for s in group}.values())
    evals = run_stages(stages, learners, study_dir, cmd, executor)
    for cfg, names, _ in groups:
        rows.update(study_rows(evals, names, cfg.seeds))
    b = learners.steps
    header = "\n".join(
        [
            f"# Baselines in {train_env}",
            "",
            f"`{' '.join(cmd)}`",
            "",
            f"{platform.platform()}, Python {platform.python_version()}, jedp {jedp.__version__}; "
            f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; this call {(time.time() - t0) / 60:.1f} min "
            f"(finished stages in `{args.study}` are reused, so a resumed call is shorter than the work it reports).",
            "",
            " ".join(
                [
                    f"Budget `{args.budget}`: {b.train_steps} training steps per learner, {b.eval_steps}-step",
                    f"evaluations on targetlist_B (seed {EVAL_SEED_OFFSET}), {args.n_envs} envs per training.",
                    f"Learners: {args.seeds} seed{'s' if args.seeds > 1 else ''} each, mean [95 % bootstrap CI",
                    "over seeds]; ablations: 1 seed; controllers: deterministic, one sequence. SR: success (tip",
                    "within 3 mm); AE: final error of every episode; NS and TL over successful episodes. TL per",
                    "decision: the tip path sampled once per RL decision (as the paper's values fit); TL: summed",
                    "every substep, the probes' own motion included (what adaptive exploration saves). Probed",
                    "decisions: the share of RL decisions that probed J (JEDP variants).",
                ]
            ),
        ]
    )
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(render(rows, header))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
