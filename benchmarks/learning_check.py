"""Learning check (outside CI): both methods must beat a random policy clearly on targetlist_A.

Trains PPO-RL and JEDP-RL on JEDP/Stomach-v0 for ``--steps`` each (default fits in ~20 min on 2 cores),
evaluates each final policy deterministically on targetlist_A over ``--eval-steps`` steps, evaluates a
uniform-random policy the same way, writes the training curves as PNG and the numbers as Markdown/JSON.

Run: ``python benchmarks/learning_check.py``
"""

from __future__ import annotations

import argparse
import json
import os
import platform
from pathlib import Path

import gymnasium as gym

import jedp  # noqa: F401
from jedp.controllers import make_controller
from jedp.evaluate.evaluate import evaluate_run
from jedp.evaluate.metrics import summarize
from jedp.evaluate.rollout import run_sequence
from jedp.report.study_figures import plot_curves, plt
from jedp.train import TrainConfig, train


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=60_000)
    ap.add_argument("--eval-steps", type=int, default=3000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="benchmarks/results")
    ap.add_argument("--runs", default="runs/learning_check")
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    results, runs = {}, {}
    for method in ("ppo", "jedp"):
        run = train(
            TrainConfig(method=method, steps=args.steps, seed=args.seed, out=args.runs),
            progress_bar=False,
            argv=["python", "benchmarks/learning_check.py"],
        )
        runs[method] = [str(run)]
        res = evaluate_run(
            run,
            target_list="A",
            total_steps=args.eval_steps,
            progress=False,
            out=out / f"learning_check_eval_{method}.json",
        )
        summary = json.loads((run / "summary.json").read_text())
        conv = json.loads((run / "convergence.json").read_text())
        results[method] = {
            "eval_targetlist_A": res["overall"],
            "train": summary,
            "convergence": conv,
            "run_dir": str(run),
        }
    env = gym.make("JEDP/Stomach-v0", target_list="A")
    rnd = run_sequence(env, make_controller("random", env, seed=args.seed), total_steps=args.eval_steps)
    results["random"] = {"eval_targetlist_A": summarize(rnd.episodes)}
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    plot_curves(axes[0], runs, "reward", "episode reward (smoothed)")
    plot_curves(axes[1], runs, "success", "training success rate (smoothed)")
    axes[1].axhline(results["random"]["eval_targetlist_A"]["SR"] / 100, color="gray", ls=":", label="random policy")
    axes[1].legend()
    fig.suptitle(f"Learning check: JEDP/Stomach-v0, {args.steps} steps per method, seed {args.seed}")
    fig.tight_layout()
    fig.savefig(out / "learning_curves.png", dpi=110)
    (out / "learning_check.json").write_text(json.dumps(results, indent=1, default=float))
    lines = [
        "# Learning check",
        "",
        f"Machine: {platform.platform()}, {os.cpu_count()} CPUs. Command: `python benchmarks/learning_check.py"
        + (f" --steps {args.steps}" if args.steps != 60_000 else "")
        + "`.",
        f"{args.steps} training steps per method (seed {args.seed}); deterministic evaluation on targetlist_A "
        f"over {args.eval_steps} steps.",
        "",
        "| policy | SR % | AE mm | NS | TL mm | train wall s | train steps/s | converged at (reward) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name in ("random", "ppo", "jedp"):
        m = results[name]["eval_targetlist_A"]
        tr = results[name].get("train", {})
        cv = results[name].get("convergence", {}).get("episode_reward", {})
        lines.append(
            f"| {name} | {m['SR']:.1f} | {m['AE']:.2f} | {m['NS']:.1f} | {m['TL']:.1f} | "
            f"{tr.get('wall_s_total', '')} | {tr.get('steps_per_s_this_session', '')} | "
            f"{cv.get('converged_at_step', '')} |"
        )
    lines += ["", "![learning curves](learning_curves.png)", ""]
    (out / "learning_check.md").write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
