"""Calibrate Stomach-v2's reach: how many decisions the ``jacobian`` controller takes to a target, by distance.

The v2 issue asks for targets placed so that the ``jacobian`` controller's successful episodes take 20-40
decisions on median (the paper's 26-32.5 navigation steps), at v1's drive speed in mm/s. This script draws
candidate targets with the anatomy's own generator (``jedp.envs.target_generation.reachable_targets``) with no
reach filter, runs the controller to each from ``--episodes`` stored starts, and tabulates the median NS, SR
and trajectory length per band of the candidate's distance from the start tip it was generated from. The
anatomy's ``TARGET_REACH_MM`` is then the band whose median NS lies in 20-40, and its episode limit twice that
band's 90th percentile of NS (both set in ``jedp/anatomies/stomach_v2.py``). The last table checks the shipped
targetlist_B with the env as registered.

    python benchmarks/v2_reach_calibration.py --out benchmarks/results/v2_reach_calibration.md
"""

from __future__ import annotations

import argparse
import itertools
import json
import tempfile
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

import jedp  # noqa: F401  (registers the envs)
from jedp.anatomies.stomach_v2 import scripted_insertion
from jedp.controllers import make_controller
from jedp.envs.target_generation import reachable_targets, write_target_lists
from jedp.evaluate.rollout import run_episode
from jedp.runs.machine import machine_info, machine_line


class _Returns(gym.Wrapper):
    """Sums each reward term over the episode (``info["reward_terms"]``)."""

    def reset(self, **kwargs):
        self.terms: dict[str, float] = {}
        return self.env.reset(**kwargs)

    def step(self, action):
        out = self.env.step(action)
        for k, v in out[4].get("reward_terms", {}).items():
            self.terms[k] = self.terms.get(k, 0.0) + v
        return out


def _episode(env: _Returns, policy, target_index: int, seed: int) -> dict:
    ep, _, _ = run_episode(env, policy, target_index=target_index, seed=seed)
    base = env.unwrapped
    start_tip = base._start_states[base.start_index].tip_mm
    return {
        "target": target_index,
        "reach_mm": float(np.linalg.norm(base.target_positions_mm[target_index] - start_tip)),
        "success": ep.success,
        "unstable": ep.unstable,
        "steps": ep.steps,
        "time_s": ep.time_s,
        "TL_decision": ep.path_per_decision_mm,
        "return_terms": dict(env.terms),
    }


def _row(label: str, sel: list[dict]) -> str:
    ok = [r for r in sel if r["success"]]
    ns = np.array([r["steps"] for r in ok], float)
    tl = np.array([r["TL_decision"] for r in ok], float)
    share = np.array([r["return_terms"]["success"] / sum(r["return_terms"].values()) for r in ok], float)

    def q(a: np.ndarray, p: float) -> float:
        return float(np.percentile(a, p)) if len(a) else float("nan")

    return (
        f"| {label} | {len(sel)} | {100 * len(ok) / len(sel):.1f} | {q(ns, 50):.0f} | "
        f"{q(ns, 25):.0f}-{q(ns, 75):.0f} | {q(ns, 90):.0f} | {q(tl, 50):.1f} | {100 * q(share, 50):.1f} % |"
    )


HEADER = (
    "| {first} | episodes | SR % | NS median | NS p25-p75 | NS p90 | TL/dec median (mm) "
    "| success bonus / return, median |\n|---|---:|---:|---:|---:|---:|---:|---:|"
)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env", default="JEDP/Stomach-v2")
    ap.add_argument("--anatomy", default="stomach_v2")
    ap.add_argument("--candidates", type=int, default=60)
    ap.add_argument("--episodes", type=int, default=4, help="episodes per candidate (each from a drawn start)")
    ap.add_argument("--max-steps", type=int, default=160, help="episode limit while calibrating")
    ap.add_argument("--controller", default="jacobian")
    ap.add_argument("--bands", default="0,20,40,60,80,100,130,170")
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument(
        "--insertion-mm", type=float, nargs=2, default=(20.0, 150.0), help="the candidates' further insertion range"
    )
    ap.add_argument("--confirm-episodes", type=int, default=100, help="episodes on the shipped targetlist_B")
    ap.add_argument("--out", default="benchmarks/results/v2_reach_calibration.md")
    args = ap.parse_args(argv)
    t0 = time.time()
    found = reachable_targets(
        args.anatomy,
        args.candidates,
        seed=args.seed,
        max_tries=20 * args.candidates,
        reach_mm=None,
        script=scripted_insertion(*args.insertion_mm),
    )
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        candidates = [t for t, _ in found]
        path = write_target_lists(args.anatomy, {"A": candidates, "B": candidates}, Path(tmp) / "c.json")
        env = _Returns(gym.make(args.env, target_list="A", targets_file=path, max_episode_steps=args.max_steps))
        policy = make_controller(args.controller, env)
        for k, (_, reach) in enumerate(found):
            for e in range(args.episodes):
                episode = _episode(env, policy, k, args.seed * 1000 + k * 10 + e)
                rows.append({"candidate": k, "generated_reach_mm": reach, **episode})
            print(f"candidate {k + 1}/{len(found)}: reach {reach:.1f} mm", flush=True)
        env.close()
    # The shipped targetlist_B with the registered env (its episode limit), targets cycled.
    env = _Returns(gym.make(args.env, target_list="B"))
    policy = make_controller(args.controller, env)
    confirm = [_episode(env, policy, k % 10, 100_000 + k) for k in range(args.confirm_episodes)]
    env.close()
    limit = gym.spec(args.env).max_episode_steps
    edges = [float(x) for x in args.bands.split(",")]
    lines = [
        "# Stomach-v2 reach calibration: the `jacobian` controller's decisions to a target, by distance",
        "",
        f"Machine: {machine_line(machine_info())}; "
        f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; wall time {(time.time() - t0) / 60:.1f} min.",
        f"Command: `python benchmarks/v2_reach_calibration.py --candidates {args.candidates} "
        f"--episodes {args.episodes} --max-steps {args.max_steps} --seed {args.seed} "
        f"--insertion-mm {args.insertion_mm[0]:g} {args.insertion_mm[1]:g} --confirm-episodes {args.confirm_episodes}`",
        "",
        f"{len(found)} candidate targets from the anatomy's generator (its green zones, on the moving mucosa; no reach "
        f"filter; inserting {args.insertion_mm[0]:g}-{args.insertion_mm[1]:g} mm further from the start), "
        f"{args.episodes} episodes each from starts drawn from the stored set, episode limit "
        f"{args.max_steps} decisions of 250 ms. Reach: the target's distance from the episode's start tip (mm). NS: "
        "decisions of the successful episodes; TL/dec: their tip path sampled once per decision; the success bonus's "
        "share of a successful episode's return (every reward term summed).",
        "",
        HEADER.format(first="reach band (mm)"),
    ]
    for lo, hi in itertools.pairwise(edges):
        sel = [r for r in rows if lo <= r["reach_mm"] < hi]
        if sel:
            lines.append(_row(f"{lo:.0f}-{hi:.0f}", sel))
    ok_b = [r for r in confirm if r["success"]]
    lines += [
        "",
        f"## The shipped targetlist_B, `{args.env}` as registered (episode limit {limit})",
        "",
        f"{len(confirm)} episodes, targets cycled, reset seeds 100000 + k; reach from each episode's drawn start. "
        f"Unstable episodes: {sum(r['unstable'] for r in confirm)}. Navigation time (simulated seconds to success), "
        f"median: {np.median([r['time_s'] for r in ok_b]) if ok_b else float('nan'):.2f} s. Reach, median "
        f"{np.median([r['reach_mm'] for r in confirm]):.1f} mm.",
        "",
        HEADER.format(first="targets"),
        _row("targetlist_B", confirm),
    ]
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(lines) + "\n")
    record = {"machine": machine_info(), "args": vars(args), "episodes": rows, "targetlist_B": confirm}
    out.with_suffix(".json").write_text(json.dumps(record, indent=1) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
