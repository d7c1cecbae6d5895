"""What a JEDP learner's policy sees of J: the scale of each J block after VecNormalize, against its clip.

The issue on J and learners asks why JEDP-RL on plain snapshot probes fell to 10 % SR while PPO-RL without J
reached 78 %: is something in the input pipeline a defect (the J features' scale against VecNormalize's clip,
``J_LIMIT`` clipping, the 25 actuation entries of J that never vary, the input width)? For each given run this
replays its final policy deterministically on Table I's sequence (targetlist B, evaluation seed 1000 + the
run's seed) with its frozen normalization, records every normalized observation the policy receives, and per
block of J (tip, tip velocity, actuation, contact force, contact flag) reports:

- the raw spread the run's VecNormalize learned (median SD of the block's entries; an SD of ~3.5e-5 is the
  floor of ``RunningMeanStd`` for an entry that never varied);
- the share of normalized values at the clip (``clip_obs``), beyond 3, their SD and mean magnitude;
- the share of raw J entries at ``J_LIMIT``.

Run: ``python benchmarks/jacobian_features.py RUN_DIR [RUN_DIR ...] --steps 1500``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

import jedp  # noqa: F401  (registers the envs)
from jedp.envs.layout import ACT_DIM, OBS_LAYOUT
from jedp.evaluate.evaluate import TrainedPolicy, make_eval_env
from jedp.evaluate.metrics import summarize
from jedp.evaluate.rollout import run_sequence
from jedp.jacobian.wrapper import J_LIMIT
from jedp.runs import folder
from jedp.runs.machine import machine_info, machine_line
from jedp.study.grid import EVAL_SEED_OFFSET

GROUPS = ("tip", "tip_velocity", "actuation", "contact_force", "contact_flag")


def measure(run: Path, steps: int) -> dict:
    cfg = folder.load_run_config(run)
    policy = TrainedPolicy(run)
    norm = folder.load_normalization(run / "vecnormalize.pkl")
    env, _ = make_eval_env(run, target_list="B")
    seen, raw = [], []
    normalize = policy.normalize

    def recording(obs: np.ndarray) -> np.ndarray:
        raw.append(np.asarray(obs, np.float64).copy())
        z = normalize(obs)
        seen.append(np.asarray(z, np.float64).copy())
        return z

    policy.normalize = recording
    res = run_sequence(env, policy, total_steps=steps, seed=EVAL_SEED_OFFSET + cfg.seed)
    env.close()
    d = OBS_LAYOUT.dim
    z = np.array(seen)[:, d:].reshape(len(seen), ACT_DIM, d)
    j = np.array(raw)[:, d:].reshape(len(raw), ACT_DIM, d)
    sd = np.sqrt(norm.obs_rms.var[d:]).reshape(ACT_DIM, d)
    blocks = {}
    for g in GROUPS:
        sl = OBS_LAYOUT.slice(g)
        b = z[:, :, sl]
        blocks[g] = {
            "raw_sd": float(np.median(sd[:, sl])),
            "at_clip": float(np.mean(np.abs(b) >= norm.clip_obs - 1e-6)),
            "beyond_3": float(np.mean(np.abs(b) > 3)),
            "z_sd": float(b.std()),
            "z_abs": float(np.abs(b).mean()),
            "at_j_limit": float(np.mean(np.abs(j[:, :, sl]) >= J_LIMIT)),
        }
    return {
        "run": str(run),
        "method": cfg.method,
        "mode": cfg.jacobian.get("mode"),
        "seed": cfg.seed,
        "SR": summarize(res.episodes)["SR"],
        "episodes": len(res.episodes),
        "clip": norm.clip_obs,
        "base_at_clip": float(np.mean(np.abs(np.array(seen)[:, :d]) >= norm.clip_obs - 1e-6)),
        "blocks": blocks,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", help="trained JEDP run folders (features=all)")
    ap.add_argument("--steps", type=int, default=1500, help="RL steps of Table I's sequence to replay")
    ap.add_argument("--out", default="benchmarks/results/jacobian_features.md")
    args = ap.parse_args()
    t0 = time.time()
    results = [measure(Path(r), args.steps) for r in args.runs]
    lines = [
        "# What a JEDP learner sees of J: each block's scale after VecNormalize",
        "",
        f"Machine: {machine_line(machine_info())}; {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; "
        f"{(time.time() - t0) / 60:.1f} min.",
        f"Command: `python {' '.join(sys.argv)}`",
        "",
        f"Each run's final policy, deterministic, over the first {args.steps} steps of Table I's sequence, with its "
        "frozen normalization. raw SD: the median over the block's entries of the SD its VecNormalize learned "
        "(3.5e-5 is the floor for an entry that never varied); at clip / > 3: shares of normalized values; z SD, "
        "mean |z|: of the normalized block; J_LIMIT: share of raw entries at the limit.",
        "",
        "| run | mode | SR here | block | raw SD | at clip | > 3 | z SD | mean abs z | J_LIMIT |",
        "|---|---|---:|---|---:|---:|---:|---:|---:|---:|",
    ]
    for r in results:
        for g, b in r["blocks"].items():
            shares = f"{b['at_clip']:.4f} | {b['beyond_3']:.4f} | {b['z_sd']:.2f} | {b['z_abs']:.2f}"
            lines.append(
                f"| `{Path(r['run']).name}` | {r['mode']} | {r['SR']:.1f} ({r['episodes']}) | {g} | {b['raw_sd']:.3g} "
                f"| {shares} | {b['at_j_limit']:.0f} |"
            )
    lines.append("")
    Path(args.out).write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
