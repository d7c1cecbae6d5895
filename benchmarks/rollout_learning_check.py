"""Learning check of asynchronous rollouts: PPO-RL trained with ``--rollout async`` against ``lockstep``.

Asynchronous rollouts change PPO's semantics slightly (observation statistics frozen within a rollout, one
action generator per env: ``jedp.train.async_rollouts``), so issue 12 asks for a learning check before a study
uses them. For each seed this trains PPO-RL both ways with the same settings (or reuses a lockstep run given
with ``--reference``, e.g. the study's own run of that seed), evaluates each final policy as the study's Table I
does (deterministic, ``--eval-steps`` on targetlist ``--target-list``, evaluation seed 1000 + seed), and
writes the numbers and the training curves.

Run: ``python benchmarks/rollout_learning_check.py`` (Stomach-v1, 80k steps, seed 0: about 25 min on 2 cores).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import jedp  # noqa: F401
from jedp.evaluate.evaluate import evaluate_run
from jedp.report.study_figures import plt, seed_curves
from jedp.runs import load_run_config
from jedp.study.grid import EVAL_SEED_OFFSET
from jedp.train import TrainConfig, train

COLORS = {"lockstep": "tab:blue", "async": "tab:orange"}


def _finished(runs: Path, args, seed: int, rollout: str) -> Path | None:
    """A finished run of an earlier call with these settings (so that a call with more seeds reuses it)."""
    for run in sorted(runs.glob(f"*__ppo__{seed}__*")):
        cfg = load_run_config(run)
        same = (cfg.env_id, cfg.steps, cfg.n_envs, cfg.rollout) == (args.env, args.steps, args.n_envs, rollout)
        if same and (run / "summary.json").exists():
            return run
    return None


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env", default="JEDP/Stomach-v1")
    ap.add_argument("--steps", type=int, default=80_000)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--n-envs", type=int, default=2)
    ap.add_argument("--eval-steps", type=int, default=10_000)
    ap.add_argument("--target-list", default="B", choices=["A", "B"])
    ap.add_argument(
        "--eval-seed-offset",
        type=int,
        default=EVAL_SEED_OFFSET,
        help="evaluation seed = this + the training seed, as in the study",
    )
    ap.add_argument("--reference", nargs="*", default=[], help="finished lockstep PPO-RL runs to reuse (by seed)")
    ap.add_argument("--runs", default="runs/rollout_learning_check")
    ap.add_argument("--out", default="benchmarks/results/rollout_learning_check.md")
    args = ap.parse_args()
    t0 = time.time()
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    reference = {}
    for run in args.reference:
        cfg = load_run_config(Path(run))
        if (cfg.method, cfg.env_id, cfg.steps, cfg.n_envs, cfg.rollout) != (
            "ppo",
            args.env,
            args.steps,
            args.n_envs,
            "lockstep",
        ):
            raise SystemExit(
                f"{run} is not a lockstep PPO-RL run of {args.env} with {args.steps} steps, {args.n_envs} envs"
            )
        reference[cfg.seed] = Path(run)
    rows, curves = [], {"lockstep": [], "async": []}
    for seed in args.seeds:
        for rollout in ("lockstep", "async"):
            run = reference.get(seed) if rollout == "lockstep" else _finished(Path(args.runs), args, seed, rollout)
            if run is None:
                cfg = TrainConfig(
                    method="ppo",
                    env_id=args.env,
                    steps=args.steps,
                    seed=seed,
                    n_envs=args.n_envs,
                    rollout=rollout,
                    out=args.runs,
                )
                run = train(cfg, progress_bar=True, argv=["python", *sys.argv])
            path = Path(args.runs) / f"eval_{rollout}_s{seed}.json"
            eval_seed = args.eval_seed_offset + seed
            cached = json.loads(path.read_text()) if path.exists() else {}
            if (cached.get("run_dir"), cached.get("seed")) == (str(run), eval_seed):
                res = cached["overall"]  # evaluated by an earlier call
            else:
                kw = {"target_list": args.target_list, "total_steps": args.eval_steps, "seed": eval_seed}
                res = evaluate_run(run, out=path, **kw)["overall"]
            summary = json.loads((run / "summary.json").read_text())
            conv = json.loads((run / "convergence.json").read_text())["episode_reward"]["converged_at_step"]
            rows.append((rollout, seed, run, res, summary, conv))
            curves[rollout].append(str(run))
            print(
                f"{rollout} seed {seed}: SR {res['SR']:.1f} %, AE {res['AE']:.2f} mm, converged at {conv}", flush=True
            )

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for ax, key, label in ((axes[0], "reward", "episode reward (smoothed)"), (axes[1], "success", "training SR")):
        for rollout, runs in curves.items():
            got = seed_curves(runs, key)
            if got is not None:
                grid, y = got
                ax.plot(grid, y.mean(axis=0), color=COLORS[rollout], label=f"PPO-RL, {rollout}")
        ax.set_xlabel("environment steps")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        ax.legend()
    fig.suptitle(f"PPO-RL on {args.env}: lockstep against asynchronous rollouts ({args.steps} steps)")
    fig.tight_layout()
    png = out.with_suffix(".png")
    fig.savefig(png, dpi=110)

    lines = [
        "# Learning check: asynchronous rollouts",
        "",
        f"Machine: {platform.platform()}, {os.cpu_count()} CPUs; {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; "
        f"this call {(time.time() - t0) / 60:.1f} min (a reused reference run is not retrained).",
        f"Command: `python {' '.join(sys.argv)}`",
        "",
        f"PPO-RL on {args.env}, {args.steps} training steps, {args.n_envs} envs, jedp/data/ppo.yml; deterministic "
        f"evaluation on targetlist_{args.target_list} over {args.eval_steps} steps (evaluation seed "
        f"{args.eval_seed_offset} + the training seed, as the study's Table I). Training rates are this machine's "
        "at the time, with other work beside some runs;"
        " `benchmarks/train_throughput.py` compares the rates properly.",
        "",
        "| rollout | seed | SR % | AE mm | NS | converged at (reward) | train steps/s | run |",
        "|---|---|---:|---:|---:|---:|---:|---|",
    ]
    for rollout, seed, run, res, summary, conv in rows:
        lines.append(
            f"| {rollout} | {seed} | {res['SR']:.1f} | {res['AE']:.2f} | {res['NS']:.1f} | {conv} "
            f"| {summary['steps_per_s_this_session']} | `{run}` |"
        )
    lines += ["", f"![curves]({png.name})", ""]
    out.write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
