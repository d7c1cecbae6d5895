"""Every baseline beside JEDP-RL, in the training anatomy's Table I and Table II conditions.

Rows, each evaluated on the study's 10,000-step targetlist_B sequence (the budget's ``eval_steps``):

* every registered non-learning controller (``jedp.controllers``): deterministic given the sequence's seed,
  so one evaluation per condition and sequence, on ``--controller-seeds`` of the learners' sequences (default
  1: seed 0's), through the study's own controller stages (as ``jedp reproduce --methods ... CONTROLLER``);
* the learners (PPO-RL, JEDP-RL, ``recurrent-ppo``, ``framestack-ppo``, ``jedp-adaptive``, ``jedp-oracle``,
  ``jedp-rr``, ``jedp-residual``, ``jedp-loop``) with ``--seeds``
  training seeds each (95 % intervals over seeds with the per-seed values: ``jedp.report.stats.cell``);
* the other JEDP ablations with one seed: the registered ``jedp-drift``, ``ppo-absolute``, ``jedp-absolute``,
  and JEDP-RL with plain snapshot probes and with the tip rows of J only (``jedp train --jacobian-mode
  snapshot`` / ``--features tip``, which are settings rather than methods); ``--setting-ablation-seeds
  jedp-snapshot=3`` trains one of them with seeds 0-2.

The learners and registered ablations train through the study's own stages in ``--study`` (a report folder of
``jedp reproduce``), so the trainings and evaluations are the study's: a later ``jedp reproduce --methods ...
--seeds N --out STUDY`` reuses them and adds the transfer-anatomy stages. Everything resumes: rerun the
same command after an interruption.

    python benchmarks/baselines.py --budget quick --seeds 3 --study reports/study_v1 \\
        --out benchmarks/results/baselines.md
"""

from __future__ import annotations

import argparse
import platform
import shutil
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import jedp
from jedp.controllers import CONTROLLERS
from jedp.methods import get_method
from jedp.methods.registry import default_study_methods
from jedp.report.stats import cell
from jedp.report.study_data import label as report_label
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
from jedp.study.grid import (
    EVAL_SEED_OFFSET,
    condition_eval_key,
    controller_condition_stages,
    evaluation_stage,
    steps_trained,
)
from jedp.study.run import for_folder
from jedp.study.runner import StageRunner
from jedp.study.stages import EVALUATE, TRAIN, Stage

LEARNERS = (
    "ppo",
    "jedp",
    "recurrent-ppo",
    "framestack-ppo",
    "jedp-adaptive",
    "jedp-oracle",
    "jedp-rr",
    "jedp-residual",
    "jedp-loop",
)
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


def setting_ablation_stages(config: StudyConfig, names: Sequence[str], seeds: int = 1) -> list[Stage]:
    """JEDP-RL with each named entry of ``SETTING_ABLATIONS`` (seeds 0 .. seeds-1), as trainings and their
    Table I/II evaluations: stages like the study's own, so the study's runner trains, resumes and reuses them."""
    b = config.steps
    stages = []
    for name in names:
        for seed in range(seeds):
            key = f"ablation_{name}_s{seed}"
            params = {
                "method": "jedp",
                "env_id": config.train_env,
                "steps": b.train_steps,
                "n_envs": config.n_envs,
                "checkpoint_every": b.checkpoint_every,
                "seed": seed,
                "jacobian": {**default_jacobian_settings(), **SETTING_ABLATIONS[name]},
            }
            trained = steps_trained(config.train_env, b.train_steps, config.n_envs)
            cost = get_method("jedp").step_cost
            stages.append(Stage(TRAIN, key, params, steps=trained, method=name, seed=seed, step_cost=cost))
            for c in CONDITIONS:
                ev_key = condition_eval_key(c.key, name, seed)
                ev = evaluation_stage(
                    ev_key, key, config.train_env, c.key, name, seed, b.eval_steps, cost, **c.env_kwargs
                )
                stages.append(ev)
    return stages


def setting_ablation_seeds(specs: Sequence[str], name: str) -> int:
    """The seeds of setting ablation ``name`` from ``--setting-ablation-seeds`` (``N`` or ``NAME=N``; the last
    that applies wins; 1 without any)."""
    n = 1
    for spec in specs:
        key, _, value = spec.rpartition("=")
        if key and key not in SETTING_ABLATIONS:
            raise ValueError(
                f"--setting-ablation-seeds {spec}: no setting ablation {key!r} ({', '.join(SETTING_ABLATIONS)})"
            )
        if not value.isdigit() or int(value) < 1:
            raise ValueError(f"--setting-ablation-seeds {spec}: the seed count must be an integer >= 1")
        if key in ("", name):
            n = int(value)
    return n


#: This script's grid in the study folder's ``state.json`` (``jedp status`` shows it beside the study's).
BASELINES_GRID = "baselines"


def run_stages(
    stages: list[Stage], config: StudyConfig, study_dir: Path, argv: list[str], executor: Executor | None = None
) -> dict[str, Any]:
    """Run (or reuse) ``stages`` in the study folder ``study_dir`` with ``executor`` (default: local, in order);
    return the evaluation results by stage key."""
    with Study(study_dir, config.settings(), grid=BASELINES_GRID) as study:  # the folder's lock, one writer
        study.record_stages([s.key for s in stages])
        adopt_cached_controllers(study, [s for s in stages if "controller" in s.params])
        progress = Progress(sum(s.steps for s in stages), argv)
        try:
            outputs = (executor or LocalExecutor()).run(stages, StageRunner(study, progress))
        finally:
            progress.close()
    return {s.key: outputs[s.key] for s in stages if s.kind == EVALUATE}


def controller_stages(config: StudyConfig, names: Sequence[str], seeds: int) -> list[Stage]:
    """The study's own Table I and II stages of each controller, on seeds 0 .. seeds-1's sequences
    (``jedp reproduce --methods ... CONTROLLER`` runs the same stages, and the transfer anatomy's too)."""
    return [stage for s in range(seeds) for name in names for stage in controller_condition_stages(config, name, s)]


def adopt_cached_controllers(study: Study, stages: Sequence[Stage]) -> int:
    """Record the controller evaluations an earlier version of this script cached in ``STUDY/controllers``
    (``controller_NAME_CONDITION.json``: seed 0's sequence, the same evaluation as the study's stage) as those
    stages' results, so they are not run again; return how many it adopted."""
    adopted = 0
    for stage in stages:
        legacy = study.out / "controllers" / f"controller_{stage.method}_{stage.condition}.json"
        if stage.seed != 0 or stage.key in study.state["evals"] or not legacy.exists():
            continue
        path = study.out / "evals" / f"{stage.key}.json"
        path.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(legacy, path)
        study.state["evals"][stage.key] = str(path)
        adopted += 1
    study.save()
    return adopted


def study_rows(evals: dict[str, Any], methods: Sequence[str], seeds: int) -> dict[str, list[list[dict]]]:
    """method -> per condition, the overall metrics of each seed."""
    return {
        m: [[evals[condition_eval_key(c.key, m, s)]["overall"] for s in range(seeds)] for c in CONDITIONS]
        for m in methods
    }


def label(name: str) -> str:
    if name in CONTROLLERS:
        return report_label(name)
    if name in SETTING_ABLATIONS:
        return f"JEDP-RL, {', '.join(f'{k}={v}' for k, v in SETTING_ABLATIONS[name].items())}"
    return f"{get_method(name).label} (`{name}`)"


def render(rows: dict[str, list[list[dict]]], header: str) -> str:
    """One table per condition: a row per decision-maker, mean [95 % interval] (per-seed values) over its seeds."""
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


Group = tuple[int, Sequence[str], list[Stage]]
"""One set of table rows: the seeds they have, their names, and their stages."""


def plan(args: argparse.Namespace) -> tuple[StudyConfig, list[Group], list[Stage]]:
    """The learners' config, the row groups, and every stage to run (each once, in one executor run so that
    Ray can put them side by side): controllers, learners, ablations, then, with ``--with-study-seeds N``,
    the rest of the study's own grid (``jedp reproduce --seeds N``'s default methods, both anatomies)."""
    train_env, transfer_env = ANATOMY_SETS[args.anatomies]

    def config(methods: Sequence[str], seeds: int) -> StudyConfig:
        # The study folder's own rollout collection (lockstep for docs/study_v1, made before 'auto').
        made = StudyConfig(args.budget, seeds, tuple(methods), train_env, transfer_env, n_envs=args.n_envs)
        return for_folder(made, args.study)

    learners = config(args.learners, args.seeds)
    groups: list[Group] = [
        (args.controller_seeds, args.controllers, controller_stages(learners, args.controllers, args.controller_seeds)),
        (args.seeds, args.learners, stomach_stages(learners)),
    ]
    if args.ablations:
        groups.append((1, args.ablations, stomach_stages(config(args.ablations, 1))))
    if args.setting_ablations:
        for name in args.setting_ablations:
            n = setting_ablation_seeds(args.setting_ablation_seeds, name)
            groups.append((n, [name], setting_ablation_stages(config(["jedp"], 1), [name], n)))
    extra = build_grid(config(default_study_methods(), args.with_study_seeds)) if args.with_study_seeds else []
    stages = list({s.key: s for group in [*(g for _, _, g in groups), extra] for s in group}.values())
    return learners, groups, stages


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """The command line (``main``'s; ``scripts/record_grids.py`` plans a past call's stages from it too)."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--budget", default="quick", help="study budget (jedp.study.BUDGETS)")
    ap.add_argument("--seeds", type=int, default=3, help="training seeds of each learner (>= 3 for CIs)")
    ap.add_argument("--anatomies", default="v1", choices=sorted(ANATOMY_SETS))
    ap.add_argument("--study", default="reports/study_v1", help="the study folder the trainings live in")
    ap.add_argument("--learners", nargs="+", default=list(LEARNERS))
    ap.add_argument("--ablations", nargs="*", default=list(ABLATION_METHODS))
    ap.add_argument("--setting-ablations", nargs="*", default=list(SETTING_ABLATIONS), choices=list(SETTING_ABLATIONS))
    ap.add_argument(
        "--setting-ablation-seeds",
        nargs="*",
        default=[],
        metavar="[NAME=]N",
        help="training seeds of the setting ablations: N for all, NAME=N for one (default 1 each)",
    )
    ap.add_argument("--controllers", nargs="*", default=list(CONTROLLERS))
    ap.add_argument(
        "--controller-seeds",
        type=int,
        default=1,
        help="evaluation sequences per controller (seed s: the sequence of the learners' seed s); a controller is "
        "deterministic given its sequence",
    )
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
    ap.add_argument(
        "--ray-cpus",
        type=int,
        default=None,
        help="with --executor ray and no --address: the local Ray instance's logical CPUs (default: the cores). A "
        "2-env training takes 2 but, its threads sharing one GIL, uses about one core (JEDP variants), so 4 on "
        "2 cores runs two side by side",
    )
    ap.add_argument(
        "--with-study-seeds",
        type=int,
        default=0,
        metavar="N",
        help="also run the rest of the study's grid for N seeds (jedp reproduce --seeds N's stages: its methods "
        "in both anatomies) in the same executor run; jedp reproduce --seeds N --out STUDY then only writes the "
        "report",
    )
    ap.add_argument("--out", default="benchmarks/results/baselines.md")
    args = ap.parse_args(argv)
    if args.address is not None and args.executor != "ray":
        ap.error("--address is for --executor ray")
    if args.ray_cpus is not None and (args.executor != "ray" or args.address is not None or args.ray_cpus < 1):
        ap.error("--ray-cpus is for --executor ray without --address, and must be >= 1")
    if args.controller_seeds < 1:
        ap.error(f"--controller-seeds must be >= 1, got {args.controller_seeds}")
    try:
        for name in args.setting_ablations:
            setting_ablation_seeds(args.setting_ablation_seeds, name)
    except ValueError as e:
        ap.error(str(e))
    if args.with_study_seeds < 0:
        ap.error(f"--with-study-seeds must be >= 0, got {args.with_study_seeds}")
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    local = {"num_cpus": args.ray_cpus} if args.ray_cpus else {}
    executor = RayExecutor(address=args.address, init_kwargs=local) if args.executor == "ray" else LocalExecutor()
    cmd = ["python", "benchmarks/baselines.py", *(sys.argv[1:] if argv is None else argv)]
    t0 = time.time()
    train_env = ANATOMY_SETS[args.anatomies][0]
    study_dir = Path(args.study)
    learners, groups, stages = plan(args)
    evals = run_stages(stages, learners, study_dir, cmd, executor)
    rows: dict[str, list[list[dict]]] = {}
    for seeds, names, _ in groups:
        rows.update(study_rows(evals, names, seeds))
    b = learners.steps
    from jedp.runs.machine import tally_machines, tally_text

    made_on = tally_text(tally_machines([evals[k].get("machine") for k in evals]))
    header = "\n".join(
        [
            f"# Baselines in {train_env}",
            "",
            f"`{' '.join(cmd)}`",
            "",
            f"{platform.platform()}, Python {platform.python_version()}, jedp {jedp.__version__}; "
            f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; this call {(time.time() - t0) / 60:.1f} min "
            f"(finished stages in `{args.study}` are reused, so a resumed call is shorter than the work it reports).",
            f"Evaluations made on: {made_on}",
            "",
            " ".join(
                [
                    f"Budget `{args.budget}`: {b.train_steps} training steps per learner, {b.eval_steps}-step",
                    f"evaluations on targetlist_B (seed {EVAL_SEED_OFFSET} + training seed), {args.n_envs} envs per",
                    "training.",
                    f"Learners: {args.seeds} seed{'s' if args.seeds > 1 else ''} each, mean [95 % interval over",
                    "seeds (jedp.report.stats.interval: Student-t below 10 seeds)] (the per-seed values); ablations:",
                    f"1 seed; controllers: deterministic, {args.controller_seeds}",
                    f"sequence{'s' if args.controller_seeds > 1 else ''} (seed 0's first). SR: success (tip",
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
