"""Record the grids of a study folder written before ``state.json`` named them (``state["grids"]``).

Such a folder's ``settings`` are its last writer's, and its sessions are not attributed, so ``jedp status``
could not tell the study from the baselines written into the same folder. This attributes them from what
the folder itself holds:

- the study grid: the settings its report (``results.json``) was written for, and the sessions up to the one
  in which the study time reached the report's ``wall_s_total``;
- the baselines grid (``--baselines ARGS``: the ``benchmarks/baselines.py`` arguments it was run with): the
  folder's current settings (the last writer's), its stage keys from the script's own plan, and the sessions
  from the one in which its first run folder that the study grid does not hold was created.

A session that ran both grids (one Ray run) is in both. Run once per folder:
``python scripts/record_grids.py docs/study_v1 --baselines "--budget quick --seeds 3 --study reports/study_v1"``.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from pathlib import Path

from jedp.runs.lock import FolderLock
from jedp.study import StudyConfig, build_grid

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
import baselines  # noqa: E402  (benchmarks/baselines.py: its plan names the baselines' stages)


def _start(session: str) -> int:
    return int(session.split("_")[1])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folder")
    ap.add_argument("--baselines", default=None, help="the benchmarks/baselines.py arguments, quoted")
    args = ap.parse_args(argv)
    folder = Path(args.folder)
    with FolderLock(folder):  # a writer of state.json, like the study itself
        return _record(folder, args, baselines, StudyConfig, build_grid)


def _record(folder: Path, args: argparse.Namespace, baselines, StudyConfig, build_grid) -> int:
    state = json.loads((folder / "state.json").read_text())
    if state.get("grids"):
        print(f"{folder} already records its grids: nothing to do")
        return 0
    info = json.loads((folder / "results.json").read_text())["info"]
    sessions = sorted(state["timing"], key=_start)
    study, total = [], 0.0
    for s in sessions:
        study.append(s)
        total += state["timing"][s]
        if total >= info["wall_s_total"]:
            break
    config = StudyConfig(
        info["budget"],
        info["seeds"],
        tuple(info["methods"]),
        info["train_env"],
        info["transfer_env"],
        n_envs=state["settings"].get("n_envs", 2),
        controllers=tuple(info.get("controllers", ())),
    )
    grids = {"study": {"settings": config.settings(), "sessions": study}}
    if args.baselines:
        _, _, stages = baselines.plan(baselines.parse_args(shlex.split(args.baselines)))
        keys = sorted({s.key for s in stages})
        study_keys = {s.key for s in build_grid(config)}
        own = [Path(state["runs"][k]).name for k in keys if k in state["runs"] and k not in study_keys]
        first = min(int(name.rsplit("__", 1)[1]) for name in own)
        started = [s for s in sessions if _start(s) <= first]
        grids["baselines"] = {
            "settings": state["settings"],
            "sessions": sessions[sessions.index(started[-1]) :],
            "stages": keys,
        }
    state["grids"] = grids
    (folder / "state.json").write_text(json.dumps(state, indent=1))
    for name, g in grids.items():
        minutes = sum(state["timing"][s] for s in g["sessions"]) / 60
        print(f"{name}: {len(g['sessions'])} sessions, {minutes:.1f} min")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
