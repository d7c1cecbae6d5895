"""Vessel-v2's acceptance: the ``jacobian`` controller's contact, SR per branch, stability and episode length.

The v2 issue's three checks for ``JEDP/Vessel-v2``: a passive link on the vessel's wall in >= 50 % of the
``jacobian`` controller's steps; that controller's SR >= 80 % in each branch; no unstable episode in 200. The
script runs the controller from the stored starts (``jedp.sim.start_states``) to every target of both shipped
lists (A and B, 5 per branch each), ``--seeds`` episodes per target, with a long calibration limit
(``--max-steps``), and reports, per branch and overall: SR within the registered episode limit and within the
calibration limit, navigation steps (NS) and navigation time (NT, simulated seconds) of the successes, the share
of steps that end with a passive link (the shaft behind the bending section) on the anatomy's wall (patches,
carina, end caps; the sheath and inlet plate excluded: ``condition_sensitivity.passive_contact``), unstable
episodes, and episodes whose tip ends outside the lumen (deeper than the patches' travel behind the wall: "left
the vessel", which the closed ends should make impossible). The registered limit is twice the 90th percentile of
NS (Stomach-v2's rule).

    python benchmarks/vessel_v2_calibration.py --out benchmarks/results/vessel_v2_calibration.md
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

import jedp  # noqa: F401  (registers the envs)
from condition_sensitivity import passive_contact, wall_geoms  # benchmarks/ is on the path
from jedp.controllers import make_controller
from jedp.runs.machine import machine_info, machine_line


def _episode(env, policy, target: int, seed: int, wall: set[int]) -> dict:
    obs, info = env.reset(seed=seed, options={"target_index": target})
    policy.reset()
    start_index = info["start_index"]
    base = env.unwrapped
    anatomy = base.physics.anatomy
    on_wall = steps = 0
    terms: dict[str, float] = {}
    while True:
        obs, _, term, trunc, info = env.step(policy(obs))
        steps += 1
        on_wall += passive_contact(base, wall)[0]
        for k, v in info["reward_terms"].items():
            terms[k] = terms.get(k, 0.0) + v
        if term or trunc:
            break
    depth = float(anatomy.lumen_depth_mm(info["tip_mm"]))
    return {
        "target": target,
        "seed": seed,
        "branch": info["branch"],
        "start_index": int(start_index),
        "success": bool(info["is_success"]),
        "unstable": bool(info["sim_unstable"]),
        "steps": steps,
        "time_s": float(info["episode_time_s"]),
        "error_mm": float(info["distance_mm"]),
        "on_wall_steps": int(on_wall),
        "tip_lumen_depth_mm": depth,
        # Behind the wall by more than a patch can be pushed out (and the robot's radius): outside the vessel.
        "left_vessel": bool(depth < -(anatomy.cfg.tissue.outward_travel_mm + base.robot_cfg.radius_mm)),
        "return_terms": terms,
    }


def _summary(sel: list[dict], limit: int) -> dict:
    ok = [r for r in sel if r["success"]]
    ok_limit = [r for r in ok if r["steps"] <= limit]
    ns = np.array([r["steps"] for r in ok], float)
    nt = np.array([r["time_s"] for r in ok_limit], float)
    share = [r["return_terms"]["success"] / sum(r["return_terms"].values()) for r in ok_limit]

    def q(a, p: float) -> float:
        return float(np.percentile(a, p)) if len(a) else float("nan")

    return {
        "episodes": len(sel),
        "SR_limit": 100.0 * len(ok_limit) / len(sel),
        "SR_calibration": 100.0 * len(ok) / len(sel),
        "NS_median": q(ns, 50),
        "NS_p25": q(ns, 25),
        "NS_p75": q(ns, 75),
        "NS_p90": q(ns, 90),
        "NT_median_s": q(nt, 50),
        "on_wall_share_steps": 100.0 * sum(r["on_wall_steps"] for r in sel) / sum(r["steps"] for r in sel),
        # Failed episodes run to the calibration limit wedged in a branch: the successes' steps alone as well.
        "on_wall_share_success_steps": 100.0 * sum(r["on_wall_steps"] for r in ok) / sum(r["steps"] for r in ok)
        if ok
        else float("nan"),
        "on_wall_share_successes": 100.0 * float(np.mean([r["on_wall_steps"] / r["steps"] for r in ok]))
        if ok
        else float("nan"),
        "unstable": sum(r["unstable"] for r in sel),
        "left_vessel": sum(r["left_vessel"] for r in sel),
        "bonus_share": 100.0 * q(share, 50),
    }


def _start(env_id: str, depth_mm: list[float] | None, bend_mm: float | None) -> dict:
    """The env's stored starts with another depth range or bend (a start calibration), as ``gym.make`` kwargs."""
    if depth_mm is None and bend_mm is None:
        return {}
    from dataclasses import replace

    from jedp.anatomies.registry import anatomy_of_env

    start = anatomy_of_env(env_id).env_kwargs["start"]
    if depth_mm is not None:
        start = replace(start, depth_mm=tuple(depth_mm))
    if bend_mm is not None:
        start = replace(start, bend_pull_mm=(0.0, bend_mm))
    return {"start": start}


def _start_flags(args: argparse.Namespace) -> str:
    """The command line's start options, as given."""
    depth = "" if args.start_depth_mm is None else " --start-depth-mm {:g} {:g}".format(*args.start_depth_mm)
    return depth + ("" if args.start_bend_mm is None else f" --start-bend-mm {args.start_bend_mm:g}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env", default="JEDP/Vessel-v2")
    ap.add_argument("--controller", default="jacobian")
    ap.add_argument("--seeds", type=int, default=10, help="episodes per target (x 20 targets)")
    ap.add_argument("--max-steps", type=int, default=160, help="calibration episode limit (decisions)")
    ap.add_argument("--out", default="benchmarks/results/vessel_v2_calibration.md")
    ap.add_argument("--from-json", default=None, help="re-render the tables from a previous run's JSON (no episodes)")
    ap.add_argument(
        "--start-depth-mm", type=float, nargs=2, default=None, help="other stored starts: drive travel LO HI (mm)"
    )
    ap.add_argument("--start-bend-mm", type=float, default=None, help="other stored starts: largest bend pull (mm)")
    args = ap.parse_args(argv)
    start = _start(args.env, args.start_depth_mm, args.start_bend_mm)
    t0 = time.time()
    limit = gym.spec(args.env).max_episode_steps
    rows = []
    machine, when = machine_info(), time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    if args.from_json:
        record = json.loads(Path(args.from_json).read_text())
        rows, machine, wall_min = record["episodes"], record["machine"], record["wall_min"]
        when = record.get("when", "?")
        for key in ("env", "controller", "seeds", "max_steps", "start_depth_mm", "start_bend_mm"):
            setattr(args, key, record["args"].get(key))
    for lst in () if args.from_json else ("A", "B"):
        env = gym.make(args.env, target_list=lst, max_episode_steps=args.max_steps, **start)
        policy = make_controller(args.controller, env)
        wall = wall_geoms(env.unwrapped)
        for target in range(len(env.unwrapped.target_positions_mm)):
            for s in range(args.seeds):
                rows.append({"list": lst, **_episode(env, policy, target, 1000 * target + s, wall)})
            done = rows[-args.seeds :]
            print(f"list {lst} target {target}: {sum(r['success'] for r in done)}/{args.seeds}", flush=True)
        env.close()
    branches = sorted({r["branch"] for r in rows})
    groups = {"overall": rows, **{b: [r for r in rows if r["branch"] == b] for b in branches}}
    summary = {k: _summary(v, limit) for k, v in groups.items()}
    if not args.from_json:
        wall_min = (time.time() - t0) / 60
    p90 = summary["overall"]["NS_p90"]
    lines = [
        f"# {args.env} acceptance: the `{args.controller}` controller's contact, SR per branch, stability",
        "",
        f"Machine: {machine_line(machine)}; {when}; wall time {wall_min:.1f} min.",
        f"Command: `python benchmarks/vessel_v2_calibration.py --seeds {args.seeds} --max-steps {args.max_steps}"
        f"{'' if args.controller == 'jacobian' else ' --controller ' + args.controller}"
        f"{_start_flags(args)} --out {args.out}`",
        "",
        f"{len(rows)} episodes: both shipped lists (A and B, 10 targets each, 5 per branch), {args.seeds} reset seeds "
        f"per target, each from a stored start in the aorta drawn by the seed; calibration limit {args.max_steps} "
        f"decisions of 250 ms, registered limit {limit}. SR@limit counts successes within the registered limit. "
        "Passive link on the wall: steps that end with a link of the shaft behind the bending section touching the "
        "vessel's patches, carina or end caps (not the sheath or the inlet plate), pooled over all episodes' steps "
        "(failed episodes run to the calibration limit), over the successes' steps, and as the mean per successful "
        "episode (`condition_sensitivity.py`'s measure). Left the vessel: the tip ends "
        "behind the wall by more than a patch's outward travel plus the robot's radius.",
        "",
        "| episodes | n | SR@limit % | SR@calibration % | NS median | NS p25-p75 | NS p90 | NT median (s) "
        "| passive link on wall: all steps | successes' steps | mean per success | unstable | left the vessel "
        "| success bonus / return |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for k, s in summary.items():
        lines.append(
            f"| {k} | {s['episodes']} | {s['SR_limit']:.1f} | {s['SR_calibration']:.1f} | {s['NS_median']:.0f} | "
            f"{s['NS_p25']:.0f}-{s['NS_p75']:.0f} | {s['NS_p90']:.0f} | {s['NT_median_s']:.2f} | "
            f"{s['on_wall_share_steps']:.1f} % | {s['on_wall_share_success_steps']:.1f} % | "
            f"{s['on_wall_share_successes']:.1f} % | {s['unstable']} | "
            f"{s['left_vessel']} | {s['bonus_share']:.1f} % |"
        )
    th = summary["overall"]
    checks = [
        (
            "passive link on the wall in >= 50 % of the controller's steps (all; successes' steps)",
            th["on_wall_share_steps"] >= 50.0 and th["on_wall_share_success_steps"] >= 50.0,
        ),
        *(
            (f"SR >= 80 % in branch {b} (registered limit)", summary[b]["SR_limit"] >= 80.0)
            for b in groups
            if b != "overall"
        ),
        (f"no unstable episode in {len(rows)}", th["unstable"] == 0),
    ]
    starts = sorted({r["start_index"] for r in rows})
    lines += [
        "",
        "SR by stored start (successes / episodes, per branch):",
        "",
        "| start | " + " | ".join(branches) + " |",
        "|---:|" + "---:|" * len(branches),
        *(
            f"| {i} | "
            + " | ".join(
                f"{sum(r['success'] for r in rows if r['start_index'] == i and r['branch'] == b)} / "
                f"{sum(1 for r in rows if r['start_index'] == i and r['branch'] == b)}"
                for b in branches
            )
            + " |"
            for i in starts
        ),
        "",
        f"Episode limit rule: 2 x NS p90 = {2 * p90:.0f} (registered: {limit}).",
        "",
        "| acceptance | met |",
        "|---|---|",
        *(f"| {name} | {'**yes**' if ok else '**no**'} |" for name, ok in checks),
    ]
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(lines) + "\n")
    record = {
        "machine": machine,
        "when": when,
        "wall_min": wall_min,
        "args": {k: v for k, v in vars(args).items() if k != "from_json"},
        "summary": summary,
        "episodes": rows,
    }
    if not args.from_json:
        out.with_suffix(".json").write_text(json.dumps(record, indent=1) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
