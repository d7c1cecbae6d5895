"""The repository stays light: no committed file over 5 MB, and a study folder keeps one seed's models per method."""

from __future__ import annotations

import subprocess
from collections import defaultdict
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
MAX_BYTES = 5 * 1024 * 1024


def _tracked() -> list[Path]:
    try:
        out = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True, timeout=60).stdout
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout")
    return [ROOT / p for p in out.decode().split("\0") if p]


def test_no_committed_file_is_over_5_mb():
    sizes = {p: p.stat().st_size for p in _tracked() if p.is_file()}
    big = [f"{p.relative_to(ROOT)} ({n / 2**20:.1f} MiB)" for p, n in sizes.items() if n > MAX_BYTES]
    assert not big, big


def test_a_study_folder_keeps_one_seeds_models_per_method():
    seeds = defaultdict(set)  # (study folder, env, method) -> seeds with a committed model
    for p in _tracked():
        if p.name == "model.zip" and p.parent.parent.name == "runs":
            env, method, seed, _ = p.parent.name.split("__")
            seeds[(p.parent.parent.parent.name, env, method)].add(seed)
    assert seeds, "no committed models at all: jedp demo's policies are gone"
    assert {k: s for k, s in seeds.items() if len(s) > 1} == {}
