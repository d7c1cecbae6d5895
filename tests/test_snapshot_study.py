"""``scripts/snapshot_study.py``: a growing study folder becomes a committable snapshot that still resumes."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "snapshot_study.py"


def _snapshot_module():
    spec = importlib.util.spec_from_file_location("snapshot_study", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _write(path: Path, text: str = "x") -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)


def test_snapshot_keeps_what_a_resume_and_the_report_need(tmp_path):
    src, dst = tmp_path / "reports" / "study", tmp_path / "docs" / "study"
    _write(src / "state.json", "{}")
    _write(src / "evals" / "table1_ppo_s0.json", "{}")
    done, half = src / "runs" / "done", src / "runs" / "half"
    for f in ("summary.json", "model.zip", "episodes.csv", "checkpoints/ckpt_1/model.zip", "tb/events"):
        _write(done / f)
    for f in ("config.yaml", "episodes.csv", "checkpoints/ckpt_1/model.zip", "checkpoints/ckpt_2/model.zip", "tb/ev"):
        _write(half / f)
    _write(half / "checkpoints" / "latest.json", json.dumps({"checkpoint": "ckpt_2", "num_timesteps": 2}))
    _write(dst / "README.md", "kept")
    _write(dst / "runs" / "stale" / "model.zip")

    lines = _snapshot_module().snapshot(src, dst)

    assert lines == ["done: finished (no checkpoints/tb)", "half: unfinished (last checkpoint)"]
    assert (dst / "README.md").read_text() == "kept" and not (dst / "runs" / "stale").exists()
    assert (dst / "state.json").exists() and (dst / "evals" / "table1_ppo_s0.json").exists()
    assert sorted(p.name for p in (dst / "runs" / "done").iterdir()) == ["episodes.csv", "model.zip", "summary.json"]
    kept = sorted(p.relative_to(dst / "runs" / "half").as_posix() for p in (dst / "runs" / "half").rglob("*"))
    assert kept == [
        "checkpoints",
        "checkpoints/ckpt_2",
        "checkpoints/ckpt_2/model.zip",
        "checkpoints/latest.json",
        "config.yaml",
        "episodes.csv",
        "tb",
        "tb/ev",
    ]
