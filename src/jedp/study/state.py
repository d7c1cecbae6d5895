"""``state.json``: the book-keeping that makes a study resumable."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any

GROWABLE = ("seeds", "methods", "controllers")
"""Settings a study folder may change between sessions: finished seeds', methods' and controllers' stages are
reused."""


class Study:
    """Book-keeping of one report folder: what is done, where it is.

    ``state["runs"]`` maps training stage keys to run folders (recorded as soon as a folder exists, so a
    killed training resumes), ``state["evals"]`` maps evaluation keys to their JSON files,
    ``state["timing"]`` holds every session's wall time and ``state["cost"]`` each finished stage's wall and CPU
    seconds (``jedp.study.cost``).
    """

    def __init__(self, out: Path, settings: dict[str, Any]) -> None:
        if out.exists() and not out.is_dir():
            raise ValueError(f"--out {out} is a file, not a folder")
        self.out = out
        self.out.mkdir(parents=True, exist_ok=True)
        self.state_path = out / "state.json"
        self._t0 = time.time()
        self._session = f"session_{int(self._t0)}_{os.getpid()}"
        self.state: dict[str, Any] = json.loads(self.state_path.read_text()) if self.state_path.exists() else {}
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
        self.save()

    def wall_s_total(self) -> float:
        """Wall time of every session so far, this one up to its last save."""
        return round(sum(self.state["timing"].values()), 1)

    def save(self) -> None:
        # Every save (one per finished stage) keeps this session's wall time, so a killed session still counts.
        self.state["timing"][self._session] = round(time.time() - self._t0, 1)
        tmp = self.state_path.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(self.state, indent=1))
        os.replace(tmp, self.state_path)
