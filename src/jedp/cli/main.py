"""``jedp`` command line: rollout, targets, train, evaluate, reproduce, status."""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import sys
import threading
from collections.abc import Iterator
from pathlib import Path


def _env_kwargs(args) -> dict:
    kw = {}
    for name in ("young_modulus", "peristalsis_scale", "poisson_ratio", "tissue_young_modulus", "tip_noise_mm"):
        v = getattr(args, name, None)
        if v is not None:
            kw[name] = v
    if getattr(args, "target_list", None):
        kw["target_list"] = args.target_list
    return kw


#: The env that ``rollout`` and ``train`` use unless ``--env`` is given.
DEFAULT_ENV = "JEDP/Stomach-v0"


def _check_out_folder(out: str | Path, flag: str = "--out") -> Path:
    """A folder path that is not an existing file (the folder itself may exist)."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"{flag} {out} is a file, not a folder")
    return out


def _check_env(env_id: str) -> str:
    import jedp  # noqa: F401  (registers the ids)
    from jedp.envs.registration import check_env_id

    return check_env_id(env_id)


class Range:
    """An argparse ``type`` for a number in a range: the check and its text for ``--help`` in one place.

    ``lo`` / ``hi`` are inclusive bounds, ``above`` / ``below`` exclusive ones; a value outside gives
    argparse's one-line error (exit 2) naming the flag and the range.
    """

    def __init__(self, kind: type, lo=None, hi=None, *, above=None, below=None) -> None:
        self.kind, self.lo, self.hi, self.above, self.below = kind, lo, hi, above, below
        self.__name__ = kind.__name__  # argparse names the type in "invalid int value" errors

    @property
    def text(self) -> str:
        parts = [
            f">= {self.lo:g}" if self.lo is not None else "",
            f"> {self.above:g}" if self.above is not None else "",
        ]
        parts += [
            f"<= {self.hi:g}" if self.hi is not None else "",
            f"< {self.below:g}" if self.below is not None else "",
        ]
        return ", ".join(p for p in parts if p)

    def __call__(self, raw: str):
        value = self.kind(raw)
        ok = (
            (self.lo is None or value >= self.lo)
            and (self.hi is None or value <= self.hi)
            and (self.above is None or value > self.above)
            and (self.below is None or value < self.below)
            and (self.kind is not float or value == value)  # NaN
        )
        if not ok:
            raise argparse.ArgumentTypeError(f"must be {self.text}, got {raw}")
        return value


def _number(p: argparse.ArgumentParser, flag: str, check: Range, help: str, **kw) -> None:
    """``p.add_argument`` for a numeric flag: its range checked on parsing and written into its help."""
    p.add_argument(flag, type=check, help=f"{help} [{check.text}]", **kw)


POSITIVE_INT = Range(int, 1)
SEED = Range(int, 0, 2**32 - 1)


def _add_env_args(
    p: argparse.ArgumentParser, target_default: str | None = None, env_default: str | None = DEFAULT_ENV
) -> None:
    from jedp.anatomies import ANATOMIES

    ids = ", ".join(e.env_id for e in ANATOMIES.values())
    later = "" if env_default else f" (default: the run's own env; with --controller: {DEFAULT_ENV})"
    p.add_argument("--env", default=env_default, help=f"registered env id ({ids}){later}")
    positive = Range(float, above=0)
    _number(p, "--young-modulus", positive, "robot Young's modulus in Pa (default: 15000)", default=None)
    _number(p, "--poisson-ratio", Range(float, 0, below=0.5), "robot Poisson ratio (default: 0.3)", default=None)
    _number(p, "--peristalsis-scale", Range(float, 0), "anatomy motion scale, 2 = doubled (default: 1)", default=None)
    _number(
        p,
        "--tissue-young-modulus",
        positive,
        "anatomy wall Young's modulus in Pa (default: "
        + ", ".join(f"{n} {e.tissue_young_modulus:g}" for n, e in ANATOMIES.items() if e.tissue_young_modulus)
        + ")",
        default=None,
    )
    _number(
        p,
        "--tip-noise-mm",
        Range(float, 0),
        "tip-sensor noise, Gaussian SD per axis in mm on every observed tip position (default: 0, the paper's; "
        "electromagnetic trackers jitter by ~0.1-0.2 mm, see docs/environments.md)",
        default=None,
    )
    p.add_argument(
        "--target-list",
        default=target_default,
        choices=["A", "B"],
        help="target list: A for training, B (unseen) for evaluation" + ("" if target_default else " (default: A)"),
    )


def cmd_rollout(args) -> int:
    import gymnasium as gym

    import jedp  # noqa: F401
    from jedp.controllers import make_controller
    from jedp.evaluate.metrics import summarize
    from jedp.evaluate.rollout import run_episode
    from jedp.report.figures import plot_rollout

    if args.episodes < 1:
        raise ValueError(f"--episodes must be >= 1, got {args.episodes}")
    out = _check_out_folder(args.out)
    env = gym.make(_check_env(args.env), **_env_kwargs(args))
    policy = make_controller(args.policy, env, **({"seed": args.seed} if args.policy == "random" else {}))
    episodes, paths = [], []
    n_targets = len(env.unwrapped.target_positions_mm)
    for k in range(args.episodes):
        ep, _, tips = run_episode(
            env, policy, target_index=k % n_targets, seed=args.seed if k == 0 else None, record_tip=True
        )
        episodes.append(ep)
        paths.append(tips)
        print(
            f"episode {k}: target {ep.target_index} {'reached' if ep.success else 'missed'} "
            f"error {ep.final_error_mm:.2f} mm, {ep.steps} steps, path {ep.path_mm:.1f} mm"
        )
    m = summarize(episodes)
    print(
        f"\n{args.policy} policy in {args.env}: SR {m['SR']:.0f} %  AE {m['AE']:.2f} mm  NS {m['NS']:.1f}  "
        f"TL {m['TL']:.1f} mm  ({m['episodes']} episodes)"
    )
    out.mkdir(parents=True, exist_ok=True)
    picture = plot_rollout(
        env.unwrapped, paths, episodes, out / "rollout.png", title=f"{args.policy} policy, {args.env}"
    )
    (out / "rollout.json").write_text(json.dumps({"metrics": m, "episodes": [e.to_dict() for e in episodes]}, indent=1))
    print(f"wrote {picture} and {out / 'rollout.json'}")
    env.close()
    return 0


def cmd_targets(args) -> int:
    import jedp  # noqa: F401
    from jedp.anatomies import ANATOMIES
    from jedp.envs.target_generation import generate_target_lists, write_target_lists

    anatomies = [n for n, e in ANATOMIES.items() if e.scripted_actuation] if args.anatomy == "all" else [args.anatomy]
    for anatomy in anatomies:
        print(f"generating targets for {anatomy} (seed {args.seed})")
        lists = generate_target_lists(anatomy, seed=args.seed, progress=True)
        path = write_target_lists(anatomy, lists, Path(args.out) / f"{anatomy}.json" if args.out else None)
        print(f"wrote {path}")
    return 0


def cmd_train(args) -> int:
    from jedp.train import TrainConfig, train

    if args.resume:
        run = train(TrainConfig(), resume=args.resume, progress_bar=not args.no_progress, total_steps=args.steps)
    else:
        kw = {"n_envs": args.n_envs} if args.n_envs is not None else {}
        cfg = TrainConfig(
            method=args.method,
            env_id=args.env,
            steps=args.steps if args.steps is not None else 100_000,
            seed=args.seed,
            out=args.out,
            hyperparams=args.hyperparams,
            checkpoint_every=args.checkpoint_every,
            checkpoint_every_s=args.checkpoint_every_s,
            env_kwargs=_env_kwargs(args),
            jacobian={
                "delta": args.delta,
                "ridge": args.ridge,
                "mode": args.jacobian_mode,
                "features": args.features,
                **({"threshold_mm": args.threshold_mm} if args.threshold_mm is not None else {}),
                # Only when not the paper's, so a run's config reads as before the option existed.
                **({"probing": args.probing} if args.probing != "sequential" else {}),
            },
            finetune_from=args.finetune,
            vec_env=args.vec_env,
            rollout=args.rollout,
            **kw,
        )
        run = train(cfg, progress_bar=not args.no_progress)
    print(f"run folder: {run}")
    from jedp.runs.folder import read_json

    conv = read_json(run / "convergence.json")["episode_reward"]
    summary = read_json(run / "summary.json")
    print(
        f"steps {summary['num_timesteps']}, {summary['steps_per_s_this_session']} steps/s, "
        f"converged (episode reward) at step {conv['converged_at_step']}"
    )
    return 0


def cmd_evaluate(args) -> int:
    from jedp.evaluate.evaluate import evaluate_controller, evaluate_run, print_report

    if (args.run_dir is None) == (args.controller is None):
        raise ValueError("give either RUN_DIR (a trained run) or --controller NAME, not both or neither")
    if args.env is not None:
        _check_env(args.env)
    if args.out is not None:
        out = Path(args.out)
        if out.is_dir():
            raise ValueError(f"--out {out} is a folder; give a JSON file path")
        if out.exists() and not args.force:
            raise ValueError(f"--out {out} exists; pass --force to overwrite it")
    common = dict(
        target_list=args.target_list or "B",
        total_steps=args.steps,
        young_modulus=args.young_modulus,
        peristalsis_scale=args.peristalsis_scale,
        tissue_young_modulus=args.tissue_young_modulus,
        tip_noise_mm=args.tip_noise_mm,
        seed=args.seed,
        out=args.out,
    )
    if args.controller is not None:
        result = evaluate_controller(args.controller, env_id=args.env or DEFAULT_ENV, **common)
    else:
        result = evaluate_run(args.run_dir, env_id=args.env, **common)
    print_report(result)
    return 0


def _study_executor(args):
    """``--executor``: the local one, or a ``RayExecutor`` (Ray is imported only then; ImportError without it)."""
    from jedp.study import LocalExecutor, RayExecutor

    if args.executor == "local":
        if args.address is not None:
            raise ValueError("--address is for --executor ray")
        return LocalExecutor()
    return RayExecutor(address=args.address)


def cmd_reproduce(args) -> int:
    import time

    from jedp.report.study_report import write_report
    from jedp.study import StudyConfig, study_session

    out = _check_out_folder(args.out)
    t0 = time.time()
    from jedp.methods.registry import default_study_methods
    from jedp.study import ANATOMY_SETS

    try:
        executor = _study_executor(args)
    except ImportError as exc:  # --executor ray without the jedp[ray] extra: say how to install it
        print(f"jedp reproduce: error: {exc}", file=sys.stderr)
        return 2

    from jedp.controllers import CONTROLLERS
    from jedp.study.run import study_anatomies

    train_env, transfer_env = ANATOMY_SETS[study_anatomies(args.anatomies, out)]
    names = args.methods or default_study_methods()
    methods = tuple(n for n in names if n not in CONTROLLERS)
    if not methods:
        raise ValueError(f"--methods needs at least one method to train besides the controllers {list(names)}")
    from jedp.study.run import study_rollout

    config = StudyConfig(
        budget=args.budget,
        seeds=args.seeds,
        methods=methods,
        controllers=tuple(n for n in names if n in CONTROLLERS),
        train_env=train_env,
        transfer_env=transfer_env,
        n_envs=args.n_envs,
        rollout=study_rollout(args.rollout, out),
    )
    # The study trains and evaluates (resumably); the report only reads what it returns. Writing the report
    # inside the session counts its time in the session's wall time, as before.
    with study_session(config, out, argv=["jedp", *sys.argv[1:]], executor=executor) as (results, info):
        print("writing figures, videos and report", flush=True)
        b = config.steps
        write_report(out, results, info, video_steps=b.video_steps, video_size=b.video_size)
    print(f"report written to {out / 'report.md'} ({time.time() - t0:.0f} s this session)")
    return 0


def cmd_demo(args) -> int:
    from jedp.cli.demo import run_demo

    run_demo(args.steps, Path(args.out), gif=not args.no_gif)
    return 0


def cmd_status(args) -> int:
    from jedp.study.status import config_of, read_state, status_markdown

    config = config_of(read_state(args.out), seeds=args.seeds, names=args.methods)
    print(status_markdown(args.out, config, rows=args.methods), end="")
    return 0


class _DefaultsFormatter(argparse.ArgumentDefaultsHelpFormatter, argparse.RawDescriptionHelpFormatter):
    """One defaults style everywhere, "(default: X)": the formatter's for every default it knows, and the same
    words in the help of options whose default is decided later (None here); examples kept as written."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        if action.default is None or action.default is False:
            return action.help
        return super()._get_help_string(action)


EXAMPLES: dict[str, tuple[str, ...]] = {
    "rollout": ("jedp rollout --env JEDP/Stomach-v1 --policy jacobian --episodes 2",),
    "targets": ("jedp targets --anatomy stomach --out /tmp/targets",),
    "train": (
        "jedp train --method jedp --env JEDP/Stomach-v1 --steps 80000 --n-envs 2 --seed 0",
        "jedp train --resume runs/JEDP-Stomach-v1__jedp__0__TIME",
        "jedp train --method jedp --finetune runs/JEDP-Stomach-v1__jedp__0__TIME --env JEDP/Vessel-v1 --steps 40000",
    ),
    "evaluate": (
        "jedp evaluate runs/JEDP-Stomach-v1__jedp__0__TIME --env JEDP/Stomach-v1 --steps 10000",
        "jedp evaluate --controller jacobian --env JEDP/Stomach-v1 --steps 2000",
    ),
    "reproduce": (
        "jedp reproduce --budget smoke --anatomies v0          # a few minutes: checks the pipeline",
        "jedp reproduce --budget quick --seeds 5 --methods ppo jedp jacobian model-less --out reports/study_v2",
        "jedp reproduce --budget quick --seeds 5 --anatomies v1 --out reports/study_v1   # the v1 study",
        "jedp reproduce --executor ray --address HEAD:6379 --budget quick --seeds 7",
    ),
    "status": ("jedp status reports/study", "jedp status docs/study_v1 --seeds 1"),
    "demo": ("jedp demo", "jedp demo --steps 300 --no-gif"),
}
"""One to three examples per command, shown at the end of its ``--help``."""


def build_parser() -> argparse.ArgumentParser:
    from jedp import __version__
    from jedp.anatomies import ANATOMIES
    from jedp.controllers import CONTROLLERS
    from jedp.jacobian.estimator import DEFAULT_DELTA, DEFAULT_RIDGE
    from jedp.jacobian.wrapper import DEFAULT_THRESHOLD_MM, PROBINGS
    from jedp.methods import METHODS
    from jedp.runs.config import DEFAULT_ROLLOUT

    fmt = _DefaultsFormatter
    p = argparse.ArgumentParser(
        prog="jedp", description="JEDP-RL for deformable endoscopes (MuJoCo + SB3)", formatter_class=fmt
    )
    p.add_argument("--version", action="version", version=f"jedp {__version__}")
    sub = p.add_subparsers(dest="command", required=True)

    def add(name: str, examples: tuple[str, ...] = (), **kw) -> argparse.ArgumentParser:
        epilog = "examples:\n" + "\n".join(f"  {e}" for e in examples) if examples else None
        return sub.add_parser(name, formatter_class=fmt, epilog=epilog, **kw)

    r = add("rollout", EXAMPLES["rollout"], help="run episodes with a baseline policy, print metrics, write a picture")
    _add_env_args(r, target_default="A")
    r.add_argument(
        "--policy",
        choices=list(CONTROLLERS),
        default="jacobian",
        help="a registered controller (jedp.controllers): jacobian = resolved-rate control on a Jacobian "
        "re-estimated every step, fixed-jacobian = one Jacobian per episode, random = uniform actions",
    )
    _number(r, "--episodes", POSITIVE_INT, "episodes to run (targets taken in turn)", default=4)
    _number(r, "--seed", SEED, "seed of the first reset and of the random policy", default=0)
    r.add_argument("--out", default="reports/rollout", help="folder for rollout.png and rollout.json")
    r.set_defaults(fn=cmd_rollout)

    t = add("targets", EXAMPLES["targets"], help="regenerate targetlist_A / targetlist_B by driving the simulator")
    t.add_argument("--anatomy", choices=[*ANATOMIES, "all"], default="all", help="which target lists")
    _number(t, "--seed", SEED, "seed of the scripted actuations", default=20250101)
    t.add_argument("--out", default=None, help="folder (default: the package's data/targets)")
    t.set_defaults(fn=cmd_targets)

    tr = add(
        "train",
        EXAMPLES["train"],
        help="train a registered method: PPO-RL (--method ppo), JEDP-RL (--method jedp), baselines, ablations",
    )
    _add_env_args(tr)
    tr.add_argument(
        "--method",
        choices=list(METHODS),
        default="jedp",
        help="a registered method (jedp.methods): "
        + "; ".join(f"{m.name} = {m.summary or m.label}" for m in METHODS.values())
        + ". The JEDP flags below apply to every jedp* method",
    )
    _number(
        tr,
        "--steps",
        POSITIVE_INT,
        "total env steps, at least one rollout (n_envs x n_steps) (default: 100000; with --resume: the run's own "
        "total unless given)",
        default=None,
    )
    _number(tr, "--seed", SEED, "seed of PPO and of the envs (env i gets seed + i)", default=0)
    _number(tr, "--n-envs", POSITIVE_INT, "parallel envs (default: CPU count)", default=None)
    tr.add_argument(
        "--vec-env",
        choices=["auto", "thread", "subproc", "dummy"],
        default="auto",
        help="how the envs run in parallel: threads of this process (auto when --n-envs > 1; MuJoCo releases "
        "the GIL), SB3's SubprocVecEnv, or sequentially",
    )
    tr.add_argument(
        "--rollout",
        choices=["auto", "lockstep", "async"],
        default=DEFAULT_ROLLOUT,
        help="auto (default): async in worker processes where the method and --n-envs allow, else lockstep (the "
        "run's config.yaml records which); lockstep: SB3's rollouts (the policy acts on all envs, then all step); "
        "async: each env runs its own policy-and-step loop in a thread (with --vec-env subproc: in its worker "
        "process, on a copy of the policy), observation statistics frozen within a rollout (PPO methods only)",
    )
    tr.add_argument("--out", default="runs", help="parent folder of the run folder")
    tr.add_argument("--hyperparams", default=None, help="rl-zoo3-style YAML (default: jedp/data/ppo.yml)")
    _number(
        tr, "--checkpoint-every", POSITIVE_INT, "env steps between checkpoints (taken after an update)", default=20_000
    )
    _number(
        tr,
        "--checkpoint-every-s",
        Range(float, above=0),
        "wall-clock seconds between checkpoints, whichever comes first (SIGINT/SIGTERM also checkpoint)",
        default=120.0,
    )
    tr.add_argument("--resume", default=None, metavar="RUN_DIR", help="continue an interrupted run")
    tr.add_argument("--finetune", default=None, metavar="RUN_DIR", help="start from a trained run's final model")
    _number(tr, "--delta", Range(float, above=0), "exploratory move size (JEDP)", default=DEFAULT_DELTA)
    _number(tr, "--ridge", Range(float, 0), "ridge lambda (JEDP)", default=DEFAULT_RIDGE)
    tr.add_argument(
        "--jacobian-mode",
        choices=["physical", "snapshot"],
        default="physical",
        help="physical: probes run on the robot (the paper); snapshot: probes rewound (an oracle ablation)",
    )
    tr.add_argument(
        "--features",
        choices=["all", "tip"],
        default="all",
        help="J over every observation entry (15, or 18 for jedp-absolute) or the tip position only",
    )
    tr.add_argument(
        "--probing",
        choices=list(PROBINGS),
        default="sequential",
        help="physical probes: the paper's sequential ones, or a realizable probing read with a drift term "
        "(loop: the paper's moves; multiplexed: several DOFs per period); see jedp.jacobian.wrapper",
    )
    _number(
        tr,
        "--threshold-mm",
        Range(float, 0),
        "jedp-adaptive: re-probe when J's prediction of the last step's tip motion misses by at least this "
        f"many mm, else update J by Broyden's rule; 0 probes every step (default: {DEFAULT_THRESHOLD_MM})",
        default=None,
    )
    tr.add_argument("--no-progress", action="store_true", help="no progress bar")
    tr.set_defaults(fn=cmd_train)

    e = add(
        "evaluate",
        EXAMPLES["evaluate"],
        help="evaluate a trained run, or a controller, over a 10,000-step acquisition sequence",
    )
    e.add_argument("run_dir", nargs="?", default=None, help="a finished training run folder")
    e.add_argument(
        "--controller", choices=list(CONTROLLERS), default=None, help="evaluate this controller instead of a run"
    )
    _add_env_args(e, target_default="B", env_default=None)
    _number(e, "--steps", POSITIVE_INT, "RL steps of the acquisition sequence", default=10_000)
    _number(e, "--seed", SEED, "seed of the first reset", default=0)
    e.add_argument("--out", default=None, help="JSON path (default: RUN_DIR/eval/...)")
    e.add_argument("--force", action="store_true", help="overwrite --out if it exists")
    e.set_defaults(fn=cmd_evaluate)

    from jedp.study.budgets import BUDGETS
    from jedp.study.config import ANATOMY_SETS, DEFAULT_ANATOMIES

    rp = add("reproduce", EXAMPLES["reproduce"], help="run the whole study and write a report folder")
    rp.add_argument(
        "--budget",
        choices=list(BUDGETS),
        default="quick",
        help="step counts: smoke (a few minutes, checks the pipeline), quick (80k training steps on v1, about "
        "3 h on 2 cores; on v2 the same number of full-length episodes, 38,912 steps; 30 min on v0), paper (the "
        "paper's)",
    )
    _number(
        rp,
        "--seeds",
        POSITIVE_INT,
        "trainings per method, the statistical unit: >= 2 adds intervals, >= 7 lets a primary claim pass Holm",
        default=1,
    )
    _number(
        rp,
        "--n-envs",
        POSITIVE_INT,
        "envs per training, pinned so that results do not depend on the machine",
        default=2,
    )
    rp.add_argument(
        "--rollout",
        choices=["auto", "lockstep", "async"],
        default=None,
        help="rollout collection of every training (see jedp train --rollout; default: a new folder auto, an "
        "existing --out folder the rollout it was made with); auto: async in worker processes for every method "
        "that supports it, lockstep for the others",
    )
    rp.add_argument(
        "--methods",
        nargs="+",
        default=None,
        metavar="METHOD",
        help="registered methods to train and compare, and non-learning controllers to evaluate beside them "
        "(jedp.controllers: every seed's evaluation sequences, no training; default: the paper's, ppo and jedp)",
    )
    rp.add_argument(
        "--anatomies",
        choices=list(ANATOMY_SETS),
        default=None,
        help=f"v2: JEDP/Stomach-v2 and JEDP/Vessel-v2 (the paper's 250 ms decisions and reach); v1: JEDP/Stomach-v1 "
        "and JEDP/Vessel-v1 (60 ms decisions, the v1 study); v0: JEDP/Stomach-v0 and JEDP/Vessel-v0 (no wall "
        f"contact). Default: a new folder {DEFAULT_ANATOMIES}, an existing --out folder the anatomies it was made "
        "with",
    )
    rp.add_argument("--out", default="reports/study", help="report folder; given again, the study resumes")
    rp.add_argument(
        "--executor",
        choices=["local", "ray"],
        default="local",
        help="local: every stage in this process, one after another; ray: every stage a Ray task (needs the "
        "jedp[ray] extra), run folders and evaluations sent back into --out",
    )
    rp.add_argument(
        "--address",
        default=None,
        metavar="ADDR",
        help="with --executor ray: the cluster to join, e.g. HEAD:6379 (default: start a local Ray instance)",
    )
    rp.set_defaults(fn=cmd_reproduce)

    st = add(
        "status",
        EXAMPLES["status"],
        help="what a study folder holds: every stage done, part-done or not started, SR per seed",
    )
    st.add_argument("out", nargs="?", default="reports/study", help="a jedp reproduce --out folder (read only)")
    _number(st, "--seeds", POSITIVE_INT, "seeds to show (default: the folder's own settings)", default=None)
    st.add_argument(
        "--methods",
        nargs="+",
        default=None,
        metavar="METHOD",
        help="methods and controllers to show, as jedp reproduce --methods (default: the folder's own settings)",
    )
    st.set_defaults(fn=cmd_status)

    d = add(
        "demo",
        EXAMPLES["demo"],
        help="a one-minute look: the shipped seed-0 PPO-RL and JEDP-RL policies and the jacobian controller on a "
        "short Stomach-v1 sequence, a table and a GIF",
    )
    _number(d, "--steps", Range(int, 50), "RL steps of the evaluation sequence per policy", default=600)
    d.add_argument("--out", default="reports/demo", help="folder for demo.gif")
    d.add_argument("--no-gif", action="store_true", help="no GIF (no rendering)")
    d.set_defaults(fn=cmd_demo)
    return p


def error_line(exc: BaseException) -> str:
    """One line in the style ``<what>: <why>`` for the errors the CLI turns into exit 2."""
    if isinstance(exc, KeyError):  # str(KeyError) is the bare quoted key; say what it is
        return f"missing key {exc}"
    if isinstance(exc, OSError) and exc.filename and exc.strerror:  # e.g. [Errno 13] Permission denied: 'x'
        return f"{exc.filename}: {exc.strerror.lower()}"
    first = str(exc).strip().splitlines()
    return first[0] if first else type(exc).__name__


class Terminated(KeyboardInterrupt):
    """SIGTERM outside a training (which checkpoints on it itself): unwind like Ctrl-C, so that ``finally``
    blocks run (a study saves ``state.json`` with its session's time) instead of the process dying."""


@contextlib.contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """Raise ``Terminated`` on SIGTERM while the command runs.

    ``kill PID`` is how a study started in the background (``nohup jedp reproduce ... &``) is stopped: such
    a process inherits SIGINT ignored, so only a training's own handler would hear ``kill -INT``.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handle(signum, frame) -> None:
        raise Terminated

    previous = signal.signal(signal.SIGTERM, handle)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from jedp.train.runner import TrainingInterrupted

    try:
        with sigterm_as_interrupt():
            return int(args.fn(args) or 0)
    except TrainingInterrupted as exc:
        hint = "rerun the same command to continue" if args.command == "reproduce" else str(exc)
        print(f"jedp {args.command}: interrupted: {hint}", file=sys.stderr)
        return 128 + exc.signum
    except Terminated:
        hint = "; rerun the same command to continue" if args.command == "reproduce" else ""
        print(f"jedp {args.command}: interrupted: SIGTERM{hint}", file=sys.stderr)
        return 128 + signal.SIGTERM
    except KeyboardInterrupt:
        print(f"jedp {args.command}: interrupted (the last checkpoint is kept)", file=sys.stderr)
        return 130
    except (ValueError, OSError, KeyError) as exc:
        if os.environ.get("JEDP_DEBUG"):
            raise
        print(f"jedp {args.command}: error: {error_line(exc)}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
