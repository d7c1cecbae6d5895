"""Target lists shipped as data (``jedp/data/targets/{anatomy}.json``): loading and resolving them.

How they are generated is in ``jedp.envs.target_generation``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

LIST_KEYS = ("A", "B")


@dataclass(frozen=True)
class Target:
    position_mm: tuple[float, float, float]
    """Where the target is (mm, world frame); for a target on the wall, where it is at the wall's rest."""
    branch: str | None
    actuation_mm: tuple[float, ...]
    """Final commanded actuation (C1..C4, M in mm) of the script that reached it."""
    patch: str | None = None
    """The wall patch's slide joint the target sits on (it moves with the patch), or None (fixed in space)."""


def load_target_lists(path: Path | None) -> dict[str, list[Target]]:
    """Load ``{"A": [...], "B": [...]}`` from a target-list file (``AnatomyEntry.targets_path()``)."""
    if path is None or not Path(path).exists():
        raise FileNotFoundError(f"no target lists at {path}; run `jedp targets` or pass target_list as an array")
    raw = json.loads(Path(path).read_text())
    return {
        key: [Target(tuple(t["position_mm"]), t["branch"], tuple(t["actuation_mm"]), t.get("patch")) for t in raw[key]]
        for key in LIST_KEYS
    }


def target_patches(target_list: str | np.ndarray, targets_file: Path | None = None) -> list[str | None]:
    """The wall patch each target of a list sits on (None for fixed targets and explicit arrays)."""
    if not isinstance(target_list, str):
        return [None] * len(np.asarray(target_list))
    key = target_list.upper().removeprefix("TARGETLIST_")
    return [t.patch for t in load_target_lists(targets_file)[key]]


def resolve_target_list(
    target_list: str | np.ndarray, targets_file: Path | None = None
) -> tuple[np.ndarray, list[str | None]]:
    """Positions (n x 3, mm) and branch labels for ``"A"``, ``"B"`` (from ``targets_file``) or an explicit array."""
    if isinstance(target_list, str):
        key = target_list.upper().removeprefix("TARGETLIST_")
        if key not in LIST_KEYS:
            raise ValueError(f"target_list must be 'A', 'B' or an (n, 3) array of mm positions, got {target_list!r}")
        targets = load_target_lists(targets_file)[key]
        return np.array([t.position_mm for t in targets], float), [t.branch for t in targets]
    arr = np.asarray(target_list, float)
    if arr.ndim != 2 or arr.shape[1] != 3 or len(arr) == 0:
        raise ValueError(f"an explicit target_list must be a finite (n, 3) array in mm, got shape {arr.shape}")
    finite = np.isfinite(arr).all(axis=1)
    if not finite.all():
        i = int(np.flatnonzero(~finite)[0])
        n_bad = int((~finite).sum())
        more = f" ({n_bad} non-finite rows)" if n_bad > 1 else ""
        raise ValueError(f"target_list must be finite (mm positions), got non-finite row {i}: {arr[i].tolist()}{more}")
    return arr, [None] * len(arr)
