"""README as a newcomer reads it: its Python example runs as written, its page stays one screen per question,
and ``jedp demo`` (its 1-minute demo) prints its table, or one line where the shipped policies are missing."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def test_the_python_example_runs_as_written(tmp_path):
    (block,) = re.findall(r"```python\n(.*?)```", README, flags=re.S)
    assert len(block.strip().splitlines()) <= 20
    proc = subprocess.run([sys.executable, "-c", block], capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    first, last = proc.stdout.strip().splitlines()[0], proc.stdout.strip().splitlines()[-1]
    assert first.startswith("(90,)")  # 15 + vec(J) (5 x 15)
    sr, ae = (float(x) for x in last.split())
    assert 0.0 <= sr <= 100.0 and ae > 0.0
    assert any((tmp_path / "runs").iterdir())


def test_readme_is_short_and_keeps_its_order():
    assert len(README.splitlines()) <= 200
    headings = [line for line in README.splitlines() if line.startswith("## ")]
    assert headings[:3] == ["## Set-up: two commands", "## A 1-minute demo", "## In Python"]
    assert "## How to cite" in headings
    for name in ("LICENSE", "CITATION.cff", "CHANGELOG.md", "constraints.txt", "mkdocs.yml"):
        assert (ROOT / name).is_file(), name


def test_demo_prints_its_table_and_names_missing_policies(tmp_path):
    jedp = [sys.executable, "-m", "jedp.cli.main", "demo"]
    tracked = subprocess.run(["git", "status", "--porcelain", "docs"], capture_output=True, text=True, cwd=ROOT)
    args = ["--steps", "60", "--no-gif", "--out", str(tmp_path / "demo")]
    proc = subprocess.run([*jedp, *args], capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    for row in ("PPO-RL", "JEDP-RL", "controller `jacobian`"):
        assert row in proc.stdout
    assert sorted(p.name for p in (tmp_path / "demo").iterdir()) == ["jacobian.json", "jedp.json", "ppo.json"]
    # The shipped run folders are left as they were (their evaluations go into --out).
    again = subprocess.run(["git", "status", "--porcelain", "docs"], capture_output=True, text=True, cwd=ROOT)
    assert again.stdout == tracked.stdout
    env = {**os.environ, "JEDP_POLICIES": str(tmp_path / "nowhere")}
    proc = subprocess.run([*jedp, "--no-gif"], capture_output=True, text=True, timeout=120, env=env)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines()[-1].startswith("jedp demo: error: ")
    assert "the shipped policy is missing" in proc.stderr
