"""Copy a study folder that is still growing into a committable snapshot (e.g. reports/study_v1 -> docs/study_v1).

Finished runs (those with ``summary.json``) keep their model, normalization, logs and convergence but lose
``checkpoints/`` and ``tb/``: later stages need only the final model. An unfinished run is copied whole but for
its older checkpoints (only the one ``checkpoints/latest.json`` names is kept), so ``jedp reproduce`` resumes
it exactly from its last checkpoint. Files already in the destination that the
source does not have (e.g. the snapshot's own README.md) are kept; runs/, evals/ and controllers/ are
replaced. The report files of a study that finished a ``--seeds`` step (report.md, figures, GIFs) are not
copied: the growing folder's report is rewritten when the next step finishes, and a finished report is
committed on its own.

Run: ``python scripts/snapshot_study.py reports/study_v1 docs/study_v1``
"""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

from jedp.runs.lock import LOCK_NAME, FolderLock

_FINISHED_RUN_SKIP = ("checkpoints", "tb")
_COPIED = ("evals", "controllers")
"""Copied whole: the study's evaluations, and benchmarks/baselines.py's cached controller evaluations."""


def snapshot(src: Path, dst: Path) -> list[str]:
    """Copy ``src``'s state.json, evals/, controllers/ and runs/ into ``dst`` (holding ``dst``'s writer lock; a
    running writer's locks are not copied); returns a line per run saying what was kept."""
    if not (src / "state.json").is_file():
        raise FileNotFoundError(f"{src} has no state.json: not a study folder")
    with FolderLock(dst):
        return _copy(src, dst)


def _copy(src: Path, dst: Path) -> list[str]:
    for sub in ("runs", *_COPIED):
        shutil.rmtree(dst / sub, ignore_errors=True)
    shutil.copy2(src / "state.json", dst / "state.json")
    for sub in _COPIED:
        if (src / sub).is_dir():
            shutil.copytree(src / sub, dst / sub)
    lines = []
    for run in sorted((src / "runs").iterdir()) if (src / "runs").is_dir() else []:
        finished = (run / "summary.json").is_file()
        ignore = shutil.ignore_patterns(*_FINISHED_RUN_SKIP, LOCK_NAME) if finished else _older_checkpoints(run)
        shutil.copytree(run, dst / "runs" / run.name, ignore=ignore)
        lines.append(f"{run.name}: {'finished (no checkpoints/tb)' if finished else 'unfinished (last checkpoint)'}")
    return lines


def _older_checkpoints(run: Path):
    """A ``copytree`` ignore that drops the checkpoints of ``run`` other than the one its latest.json names."""
    pointer = run / "checkpoints" / "latest.json"
    latest = json.loads(pointer.read_text())["checkpoint"] if pointer.is_file() else None

    def ignore(folder: str, names: list[str]) -> list[str]:
        locks = [LOCK_NAME] if LOCK_NAME in names else []
        if latest is None or Path(folder) != run / "checkpoints":
            return locks
        return locks + [n for n in names if n.startswith("ckpt_") and n != latest]

    return ignore


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("src", type=Path)
    ap.add_argument("dst", type=Path)
    args = ap.parse_args()
    for line in snapshot(args.src, args.dst):
        print(line)


if __name__ == "__main__":
    main()
