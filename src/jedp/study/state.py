"""``state.json``: the book-keeping that makes a study resumable."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any

from jedp.runs.folder import read_json, write_atomic
from jedp.runs.lock import FolderLock

GROWABLE = ("seeds", "methods", "controllers")
"""Settings a study folder may change between sessions: finished seeds', methods' and controllers' stages are
reused."""


def read_state_file(path: Path) -> dict[str, Any]:
    """A study's ``state.json``, with a one-line error naming it where it is corrupt or not a study's."""
    state = read_json(path, "study state")
    if not isinstance(state, dict):
        raise ValueError(f"{path}: not a study state (a JSON object was expected)")
    return state


#: The grid ``jedp reproduce`` writes; ``benchmarks/baselines.py`` writes its own (``"baselines"``).
STUDY_GRID = "study"


class Study:
    """Book-keeping of one report folder: what is done, where it is. Use it as a context manager (or call
    ``close``): it holds the folder's writer lock (``jedp.runs.lock``) from construction to close.

    ``state["runs"]`` maps training stage keys to run folders (recorded as soon as a folder exists, so a
    killed training resumes), ``state["evals"]`` maps evaluation keys to their JSON files,
    ``state["timing"]`` holds every session's wall time and ``state["cost"]`` each finished stage's wall and CPU
    seconds (``jedp.study.cost``). ``state["grids"]`` names each grid written into the folder (the study's,
    the baselines') with its settings and sessions, so that ``jedp status`` can tell them apart.
    """

    def __init__(self, out: Path, settings: dict[str, Any], grid: str = STUDY_GRID) -> None:
        if out.exists() and not out.is_dir():
            raise ValueError(f"--out {out}: is a file, not a folder")
        self.out = out
        self.out.mkdir(parents=True, exist_ok=True)
        self._lock = FolderLock(out)
        self._lock.acquire()
        try:
            self._open(settings, grid)
        except BaseException:
            self._lock.release()
            raise

    def _open(self, settings: dict[str, Any], grid: str) -> None:
        out = self.out
        self.state_path = out / "state.json"
        self._t0 = time.time()
        self._session = f"session_{int(self._t0)}_{os.getpid()}"
        self.grid = grid
        self.state: dict[str, Any] = read_state_file(self.state_path) if self.state_path.exists() else {}
        prev = self.state.get("settings")
        # Stage keys name their method and seed, so a folder grows to more seeds or methods and reuses what is
        # done; anything else changes every stage. Older folders pinned budget and seeds only.
        pinned = [k for k in (prev or {}) if k not in GROWABLE]
        if prev and any(prev[k] != settings.get(k) for k in pinned):
            raise ValueError(
                f"{out} holds a study with {prev}; use another --out for {settings} (or delete state.json)"
            )
        self.state["settings"] = settings
        self.state.setdefault("runs", {})
        self.state.setdefault("evals", {})
        self.state.setdefault("timing", {})
        self.state.setdefault("cost", {})
        grids = self.state.setdefault("grids", {})
        if not grids and self.state["timing"]:
            # A folder from before grids were recorded: its earlier sessions are taken as this grid's.
            grids[grid] = {"settings": settings, "sessions": sorted(self.state["timing"])}
        entry = grids.setdefault(grid, {"settings": settings, "sessions": []})
        entry["settings"] = settings
        entry["sessions"].append(self._session)
        self.save()

    def __enter__(self) -> Study:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Save this session's time and release the folder's lock."""
        try:
            self.save()
        finally:
            self._lock.release()

    def record_stages(self, keys: list[str]) -> None:
        """Note the stage keys this grid consists of (``jedp status`` counts a grid's completion by them)."""
        entry = self.state["grids"][self.grid]
        entry["stages"] = sorted(set(entry.get("stages", [])) | set(keys))
        self.save()

    def wall_s_total(self) -> float:
        """Wall time of this grid's sessions so far (this one up to its last save): another grid written into
        the same folder (the baselines') does not count."""
        sessions = self.state["grids"][self.grid]["sessions"]
        return round(sum(self.state["timing"].get(k, 0.0) for k in sessions), 1)

    def save(self) -> None:
        # Every save (one per finished stage) keeps this session's wall time, so a killed session still counts.
        self.state["timing"][self._session] = round(time.time() - self._t0, 1)
        write_atomic(self.state_path, json.dumps(self.state, indent=1))
