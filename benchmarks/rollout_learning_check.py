"""Learning check of asynchronous rollouts: PPO-RL trained with ``--rollout async`` against ``lockstep``.

Asynchronous rollouts change PPO's semantics slightly (observation statistics frozen within a rollout, one
action generator per env: ``jedp.train.async_rollouts``), so before they may become the default training path
the MuJoCo-4.2 issue asks for a learning check *powered* for it: enough seeds per arm that the 95 % interval of
the difference in final training SR (async - lockstep) lies within +-10 SR points.

- **Outcome**: a run's final training SR, the mean smoothed training SR over its last 20 % of steps (the
  plateau level of ``jedp.runs.learning``, the statistics issue's rule); beside it the Table I evaluation of
  its final policy (deterministic, ``--eval-steps`` on targetlist ``--target-list``, evaluation seed 1000 + seed).
- **Seeds needed**: with seed-to-seed SD ``s`` per arm, the Welch interval's half-width is about
  ``t * s * sqrt(2 / n)``; ``n = 2 (t s / 10)^2`` seeds per arm (s = 25: 50; the 5-seed v1 study's PPO-RL
  training SR has s = 18.5: 27). The report prints the estimate from the seeds recorded so far.
- **Across sessions**: every finished seed of an arm goes into the record (``--record``, committed JSON: the
  outcome, the evaluation, a 40-point training-SR curve for the figure, the machine), and a later call skips
  what is recorded with the same settings; run folders are scratch (``--runs``). The two arms of a seed run
  back to back, so both see the same host.

Run: ``python benchmarks/rollout_learning_check.py --seeds 0-49`` (Stomach-v1, 80k steps: about 8 min per seed
for both arms on 2 cores); ``--report-only`` rewrites the table from the record.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import sys
import time
from pathlib import Path

import numpy as np

import jedp  # noqa: F401
from jedp.runs.learning import TAIL_FRACTION, learning, smooth_success
from jedp.runs.machine import machine_info, machine_line

ARMS = ("lockstep", "async")
#: Each arm's fastest vec env (``benchmarks/results/train_throughput.md``); async rollouts give the same results
#: on threads and in worker processes, lockstep ones too (tests in test_train).
VEC_ENV = {"lockstep": "thread", "async": "subproc"}
COLORS = {"lockstep": "tab:blue", "async": "tab:orange"}
CURVE_POINTS = 40
#: The precision the issue asks for: the 95 % interval of the difference within +-10 SR points.
TARGET_HALF_WIDTH = 10.0
#: Fewer seeds than this give too rough an SD to call the check powered, whatever the interval's width.
MIN_SEEDS = 10


def parse_seeds(text: list[str]) -> list[int]:
    """``0 1 2`` or ``0-49`` (inclusive ranges) into a sorted list of seeds."""
    seeds: set[int] = set()
    for part in text:
        lo, _, hi = part.partition("-")
        seeds.update(range(int(lo), int(hi or lo) + 1))
    return sorted(seeds)


def settings(args) -> dict:
    """What a recorded seed must match to be reused."""
    return {
        "env_id": args.env,
        "steps": args.steps,
        "n_envs": args.n_envs,
        "eval_steps": args.eval_steps,
        "target_list": args.target_list,
        "eval_seed_offset": args.eval_seed_offset,
    }


def load_record(path: Path, want: dict) -> dict:
    if not path.exists():
        return {"settings": want, "runs": []}
    rec = json.loads(path.read_text())
    if rec["settings"] != want:
        raise SystemExit(f"{path} was recorded with {rec['settings']}, not {want}: pass another --record")
    return rec


def save_record(path: Path, rec: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(rec, indent=1))
    os.replace(tmp, path)


def run_one(args, seed: int, arm: str) -> dict:
    """Train one arm of one seed, evaluate it, and return its record entry (the run folder is then scratch)."""
    from jedp.evaluate.evaluate import evaluate_run
    from jedp.report.study_data import curve
    from jedp.train import TrainConfig, train

    runs = Path(args.runs)
    cfg = TrainConfig(
        method="ppo",
        env_id=args.env,
        steps=args.steps,
        seed=seed,
        n_envs=args.n_envs,
        rollout=arm,
        vec_env=VEC_ENV[arm],
        out=str(runs),
    )
    t0 = time.time()
    run = train(cfg, progress_bar=False, argv=["python", *sys.argv])
    train_s = time.time() - t0
    ev = evaluate_run(
        run,
        out=run / "eval.json",
        target_list=args.target_list,
        total_steps=args.eval_steps,
        seed=args.eval_seed_offset + seed,
    )["overall"]
    steps, success = curve(str(run), "success")
    learn = learning(steps, success, args.steps)
    smooth, _ = smooth_success(success)
    grid = np.linspace(steps[0], steps[-1], CURVE_POINTS)
    entry = {
        "arm": arm,
        "seed": seed,
        "final_train_sr": round(100 * learn.plateau, 2),
        "end_train_sr": round(100 * learn.end, 2),
        "at_plateau": learn.at_plateau,
        "episodes": learn.episodes,
        "eval": {k: ev[k] for k in ("SR", "AE", "NS", "TL") if k in ev},
        "curve_steps": [int(x) for x in grid],
        "curve_sr": [round(float(x), 4) for x in np.interp(grid, steps, smooth)],
        "train_wall_s": round(train_s, 1),
        "machine": machine_info(),
        "when": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
    }
    if not args.keep_runs:
        shutil.rmtree(run, ignore_errors=True)
    return entry


def welch(x: np.ndarray, y: np.ndarray) -> tuple[float, float, float]:
    """Mean of y - x and its 95 % Welch interval (NaN bounds with fewer than 2 seeds per arm)."""
    from scipy import stats

    d = float(y.mean() - x.mean())
    if len(x) < 2 or len(y) < 2:
        return d, float("nan"), float("nan")
    vx, vy = x.var(ddof=1) / len(x), y.var(ddof=1) / len(y)
    se = math.sqrt(vx + vy)
    if se == 0:
        return d, d, d
    df = (vx + vy) ** 2 / (vx**2 / (len(x) - 1) + vy**2 / (len(y) - 1))
    t = float(stats.t.ppf(0.975, df))
    return d, d - t * se, d + t * se


def seeds_needed(sd: float, half_width: float = TARGET_HALF_WIDTH) -> int:
    """Seeds per arm for a 95 % interval of a difference of two means within +-half_width (t at ~98 df)."""
    return math.ceil(2 * (1.984 * sd / half_width) ** 2)


def paired(rec: dict) -> dict[str, dict[int, dict]]:
    """The recorded runs by arm and seed, only seeds with both arms."""
    by = {a: {r["seed"]: r for r in rec["runs"] if r["arm"] == a} for a in ARMS}
    both = set(by["lockstep"]) & set(by["async"])
    return {a: {s: by[a][s] for s in sorted(both)} for a in ARMS}


def report(rec: dict, out: Path, command: str) -> str:
    from jedp.report.study_figures import plt

    arms = paired(rec)
    seeds = list(arms["lockstep"])
    st = rec["settings"]
    lines = [
        "# Learning check: asynchronous rollouts, powered for +-10 SR points",
        "",
        f"PPO-RL on {st['env_id']}, {st['steps']} training steps, {st['n_envs']} envs, jedp/data/ppo.yml, "
        "`--rollout lockstep` (SB3's, the default) against `--rollout async` (on threads and in actor processes "
        "respectively, each arm's fastest: the vec env does not change either arm's results). Final training SR: "
        f"the mean smoothed training SR over the last {TAIL_FRACTION:.0%} of steps (`jedp.runs.learning`). "
        "Evaluation: deterministic, "
        f"targetlist_{st['target_list']}, {st['eval_steps']} steps, evaluation seed "
        f"{st['eval_seed_offset']} + seed (the study's Table I).",
        f"Command: `{command}` (the record `{out.with_suffix('.json').name}` holds every seed; a call skips the "
        "recorded ones).",
        "",
    ]
    machines = sorted({machine_line(r["machine"]) for r in rec["runs"]})
    lines += [f"Machine{'s' if len(machines) > 1 else ''}: " + "; ".join(machines), ""]
    if not seeds:
        lines.append("No seed has both arms recorded yet.")
        return "\n".join(lines)
    fin = {a: np.array([arms[a][s]["final_train_sr"] for s in seeds]) for a in ARMS}
    evs = {a: np.array([arms[a][s]["eval"]["SR"] for s in seeds]) for a in ARMS}
    d, lo, hi = welch(fin["lockstep"], fin["async"])
    de, loe, hie = welch(evs["lockstep"], evs["async"])
    sd = {a: float(fin[a].std(ddof=1)) if len(seeds) > 1 else float("nan") for a in ARMS}
    pooled = math.sqrt((sd["lockstep"] ** 2 + sd["async"] ** 2) / 2) if len(seeds) > 1 else float("nan")
    need = seeds_needed(pooled) if math.isfinite(pooled) else None
    half = (hi - lo) / 2 if math.isfinite(lo) else float("nan")
    powered = len(seeds) >= MIN_SEEDS and math.isfinite(half) and half <= TARGET_HALF_WIDTH

    def num(x: float, fmt: str = ".1f") -> str:
        return format(x, fmt) if math.isfinite(x) else "n/a"

    lines += [
        f"**{len(seeds)} seed{'s' if len(seeds) > 1 else ''} per arm** ({seeds[0]}-{seeds[-1]}"
        + ("" if seeds == list(range(seeds[0], seeds[-1] + 1)) else ", with gaps")
        + ").",
        "",
        "| | lockstep | async | async - lockstep [95 % Welch interval] |",
        "|---|---:|---:|---:|",
        f"| final training SR % (mean, SD over seeds) | {fin['lockstep'].mean():.1f} ({num(sd['lockstep'])}) "
        f"| {fin['async'].mean():.1f} ({num(sd['async'])}) | **{d:+.1f}** [{num(lo, '+.1f')}, {num(hi, '+.1f')}] |",
        f"| Table I SR % (mean) | {evs['lockstep'].mean():.1f} | {evs['async'].mean():.1f} "
        f"| {de:+.1f} [{num(loe, '+.1f')}, {num(hie, '+.1f')}] |",
        f"| runs at plateau | {sum(arms['lockstep'][s]['at_plateau'] for s in seeds)}/{len(seeds)} "
        f"| {sum(arms['async'][s]['at_plateau'] for s in seeds)}/{len(seeds)} | |",
        f"| training wall time per run [s] (median; other work beside some) "
        f"| {np.median([arms['lockstep'][s]['train_wall_s'] for s in seeds]):.0f} "
        f"| {np.median([arms['async'][s]['train_wall_s'] for s in seeds]):.0f} | |",
        "",
        f"Interval half-width {num(half)} SR points against the goal of {TARGET_HALF_WIDTH:.0f}: "
        + (
            "**powered**."
            if powered
            else "**not yet powered**; "
            + (
                f"at the pooled SD so far ({pooled:.1f}) the goal needs about {max(need or 0, MIN_SEEDS)} seeds "
                f"per arm (at least {MIN_SEEDS})."
                if need is not None
                else f"an SD needs 2 seeds; at the study's PPO-RL SD (18.5) the goal needs about "
                f"{seeds_needed(18.5)} seeds per arm, at 25 about {seeds_needed(25.0)}."
            )
        ),
        "",
        "| seed | lockstep final train SR | async final train SR | lockstep Table I SR | async Table I SR |",
        "|---:|---:|---:|---:|---:|",
    ]
    for s in seeds:
        a, b = arms["lockstep"][s], arms["async"][s]
        lines.append(
            f"| {s} | {a['final_train_sr']:.1f} | {b['final_train_sr']:.1f} | {a['eval']['SR']:.1f} "
            f"| {b['eval']['SR']:.1f} |"
        )
    fig, ax = plt.subplots(figsize=(7, 4))
    for arm in ARMS:
        ys = np.array([arms[arm][s]["curve_sr"] for s in seeds])
        x = np.array(arms[arm][seeds[0]]["curve_steps"])
        m = ys.mean(axis=0)
        ax.plot(x, m, color=COLORS[arm], label=f"{arm} ({len(seeds)} seeds)")
        if len(seeds) > 1:
            half_band = 1.96 * ys.std(axis=0, ddof=1) / math.sqrt(len(seeds))
            ax.fill_between(x, m - half_band, m + half_band, color=COLORS[arm], alpha=0.2)
    ax.set_xlabel("environment steps")
    ax.set_ylabel("training SR (smoothed; mean and 95 % band over seeds)")
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title(f"PPO-RL on {st['env_id']}: lockstep against asynchronous rollouts")
    fig.tight_layout()
    png = out.with_suffix(".png")
    fig.savefig(png, dpi=110)
    lines += ["", f"![training SR]({png.name})", ""]
    return "\n".join(lines)


def main() -> None:
    from jedp.study.grid import EVAL_SEED_OFFSET

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env", default="JEDP/Stomach-v1")
    ap.add_argument("--steps", type=int, default=80_000)
    ap.add_argument("--seeds", nargs="+", default=["0"], help="seeds or inclusive ranges, e.g. 0-49")
    ap.add_argument("--n-envs", type=int, default=2)
    ap.add_argument("--eval-steps", type=int, default=10_000)
    ap.add_argument("--target-list", default="B", choices=["A", "B"])
    ap.add_argument("--eval-seed-offset", type=int, default=EVAL_SEED_OFFSET, help="evaluation seed = this + seed")
    ap.add_argument("--runs", default="runs/rollout_learning_check", help="scratch run folders")
    ap.add_argument("--keep-runs", action="store_true", help="keep each run folder after it is recorded")
    ap.add_argument("--out", default="benchmarks/results/rollout_learning_check.md")
    ap.add_argument("--report-only", action="store_true", help="rewrite the report from the record; train nothing")
    ap.add_argument("--stop-when-powered", action="store_true", help="stop once the interval is within +-10")
    args = ap.parse_args()
    out = Path(args.out)
    path = out.with_suffix(".json")
    rec = load_record(path, settings(args))
    command = "python benchmarks/rollout_learning_check.py --seeds 0-49"
    if not args.report_only:
        shutil.rmtree(args.runs, ignore_errors=True)  # scratch: an interrupted run is trained again
        done = {(r["arm"], r["seed"]) for r in rec["runs"]}
        for seed in parse_seeds(args.seeds):
            for arm in ARMS:
                if (arm, seed) in done:
                    continue
                entry = run_one(args, seed, arm)
                rec["runs"].append(entry)
                save_record(path, rec)
                print(
                    f"{arm} seed {seed}: final training SR {entry['final_train_sr']:.1f} %, Table I SR "
                    f"{entry['eval']['SR']:.1f} %, {entry['train_wall_s']:.0f} s",
                    flush=True,
                )
            text = report(rec, out, command)
            out.write_text(text)
            if args.stop_when_powered and "**powered**" in text:
                break
    text = report(rec, out, command)
    out.write_text(text)
    print(text)


if __name__ == "__main__":
    main()
