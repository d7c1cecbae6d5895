"""``jedp demo``: a one-minute look at the study's result, from the policies the repository ships.

It evaluates the 5-seed study's seed-0 PPO-RL and JEDP-RL policies (``SHIPPED``, in ``docs/study_v1/runs``)
and the ``jacobian`` resolved-rate controller on a short targetlist_B sequence of the study's default training
anatomy, prints one table, and writes a GIF of JEDP-RL's first episode (skipped, with a line saying so, where
no headless GL exists).
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import jedp
from jedp.study.config import ANATOMY_SETS

#: The shipped policies: run folders of the 5-seed v1 study's seed 0 (``docs/study_v1/README.md``, "Models kept").
SHIPPED = {
    "ppo": "JEDP-Stomach-v1__ppo__0__1797343744",
    "jedp": "JEDP-Stomach-v1__jedp__0__1797344614",
}
#: Where they live: ``$JEDP_POLICIES``, else ``docs/study_v1/runs`` of the checkout jedp is installed from.
POLICIES_ENV = "JEDP_POLICIES"
CONTROLLER = "jacobian"


def policies_dir() -> Path:
    """The folder holding the ``SHIPPED`` run folders."""
    if os.environ.get(POLICIES_ENV):
        return Path(os.environ[POLICIES_ENV])
    return Path(jedp.__file__).resolve().parents[2] / "docs" / "study_v1" / "runs"


def shipped_runs() -> dict[str, Path]:
    """The shipped run folders by method; a one-line error naming the folder where one is missing."""
    root = policies_dir()
    runs = {m: root / name for m, name in SHIPPED.items()}
    missing = [str(r) for r in runs.values() if not (r / "model.zip").is_file()]
    if missing:
        raise FileNotFoundError(
            f"{missing[0]}: the shipped policy is missing (jedp demo needs a checkout with docs/study_v1/runs, or "
            f"{POLICIES_ENV}=FOLDER holding {', '.join(SHIPPED.values())})"
        )
    return runs


def run_demo(steps: int, out: Path, gif: bool = True) -> list[dict]:
    """Evaluate the shipped policies and the controller over ``steps`` steps; print a table; write the GIF."""
    from rich.console import Console
    from rich.table import Table

    from jedp.evaluate.evaluate import evaluate_controller, evaluate_run
    from jedp.methods import get_method
    from jedp.report.videos import record_episode_gif

    env_id = ANATOMY_SETS["v1"][0]
    runs = shipped_runs()
    rows = []
    # The evaluations go into ``out``, never into the shipped run folders (the repository stays as it is).
    for method, run in runs.items():
        t0 = time.time()
        result = evaluate_run(run, env_id=env_id, total_steps=steps, progress=False, out=out / f"{method}.json")
        rows.append({"who": get_method(method).label, **result["overall"], "s": time.time() - t0})
    t0 = time.time()
    result = evaluate_controller(
        CONTROLLER, env_id=env_id, total_steps=steps, progress=False, out=out / f"{CONTROLLER}.json"
    )
    rows.append({"who": f"controller `{CONTROLLER}`", **result["overall"], "s": time.time() - t0})
    table = Table(title=f"{env_id}, targetlist_B, {steps} steps (the 5-seed study's seed 0)")
    for col in ("policy", "episodes", "SR %", "AE mm", "NS", "seconds"):
        table.add_column(col, justify="right")
    for r in rows:
        table.add_row(
            r["who"], str(r["episodes"]), f"{r['SR']:.1f}", f"{r['AE']:.2f}", f"{r['NS']:.1f}", f"{r['s']:.0f}"
        )
    Console().print(table)
    print("A short sequence: the study evaluates 10,000 steps per policy (docs/study_v1/report.md).")
    if gif:
        made = record_episode_gif(runs["jedp"], env_id, out / "demo.gif", steps=150, size=(360, 480))
        print(f"wrote {made}" if isinstance(made, Path) else made)
    return rows
