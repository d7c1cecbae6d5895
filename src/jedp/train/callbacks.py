"""Training callbacks: the episode curve on disk and atomic, resumable checkpoints."""

from __future__ import annotations

import csv
import json
import os
import shutil
import time
from pathlib import Path

from stable_baselines3.common.callbacks import BaseCallback

EPISODE_FIELDS = ("step", "episode", "reward", "length", "success", "path_mm", "probe_path_mm", "distance_mm", "wall_s")


def read_episodes(path: str | Path) -> list[dict[str, float]]:
    path = Path(path)
    if not path.exists():
        return []
    with path.open(newline="") as fh:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(fh)]


def truncate_episodes(path: Path, max_step: int) -> int:
    """Drop rows logged after ``max_step`` (they belong to progress a resumed run will redo)."""
    rows = [r for r in read_episodes(path) if r["step"] <= max_step]
    tmp = path.with_suffix(".csv.tmp")
    with tmp.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=EPISODE_FIELDS)
        w.writeheader()
        for r in rows:
            w.writerow({k: (int(r[k]) if k in ("step", "episode", "length") else r[k]) for k in EPISODE_FIELDS})
    os.replace(tmp, path)
    return len(rows)


class EpisodeLog(BaseCallback):
    """Append one CSV row per finished episode (from SB3's Monitor ``info["episode"]``)."""

    def __init__(self, path: Path, start_episode: int = 0) -> None:
        super().__init__()
        self.path = Path(path)
        self.episode = start_episode
        self._fh = None
        self._writer = None
        self._t0 = time.time()

    def _on_training_start(self) -> None:
        new = not self.path.exists()
        self._fh = self.path.open("a", newline="")
        self._writer = csv.DictWriter(self._fh, fieldnames=EPISODE_FIELDS)
        if new:
            self._writer.writeheader()

    def _on_step(self) -> bool:
        for info in self.locals.get("infos", []):
            ep = info.get("episode")
            if ep is None:
                continue
            self.episode += 1
            self._writer.writerow(
                {
                    "step": self.num_timesteps,
                    "episode": self.episode,
                    "reward": round(float(ep["r"]), 5),
                    "length": int(ep["l"]),
                    "success": float(ep.get("is_success", 0.0)),
                    "path_mm": round(float(ep.get("path_length_mm", 0.0)), 4),
                    "probe_path_mm": round(float(ep.get("probe_path_mm", 0.0)), 4),
                    "distance_mm": round(float(ep.get("distance_mm", 0.0)), 4),
                    "wall_s": round(time.time() - self._t0, 2),
                }
            )
            self.logger.record_mean("rollout/success_rate_ep", float(ep.get("is_success", 0.0)))
        return True

    def flush(self) -> None:
        if self._fh is not None:
            self._fh.flush()
            os.fsync(self._fh.fileno())

    def _on_training_end(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None


def save_checkpoint(model, run_dir: Path, *, episodes: int, keep: int = 2) -> Path:
    """Write model + normalization statistics atomically; point ``checkpoints/latest.json`` at them.

    Everything is written into a temporary folder that is renamed into place, and the pointer file is
    replaced atomically, so a kill at any instant leaves the previous checkpoint intact.
    """
    ck_root = run_dir / "checkpoints"
    ck_root.mkdir(parents=True, exist_ok=True)
    step = int(model.num_timesteps)
    final = ck_root / f"ckpt_{step:010d}"
    tmp = ck_root / f".tmp_{step:010d}_{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    model.save(tmp / "model.zip")
    venv = model.get_vec_normalize_env()
    if venv is not None:
        venv.save(str(tmp / "vecnormalize.pkl"))
    (tmp / "state.json").write_text(json.dumps({"num_timesteps": step, "episodes": episodes}))
    shutil.rmtree(final, ignore_errors=True)
    os.replace(tmp, final)
    pointer = ck_root / "latest.json"
    ptmp = ck_root / ".latest.json.tmp"
    ptmp.write_text(json.dumps({"checkpoint": final.name, "num_timesteps": step, "episodes": episodes}))
    os.replace(ptmp, pointer)
    for old in sorted(ck_root.glob("ckpt_*"))[:-keep]:
        shutil.rmtree(old, ignore_errors=True)
    return final


def latest_checkpoint(run_dir: Path) -> tuple[Path, dict] | None:
    pointer = Path(run_dir) / "checkpoints" / "latest.json"
    if not pointer.exists():
        return None
    meta = json.loads(pointer.read_text())
    return pointer.parent / meta["checkpoint"], meta


class Checkpoint(BaseCallback):
    """Save an atomic checkpoint every ``every`` environment steps."""

    def __init__(self, run_dir: Path, every: int, episode_log: EpisodeLog) -> None:
        super().__init__()
        self.run_dir = Path(run_dir)
        self.every = max(1, int(every))
        self.episode_log = episode_log
        self._last = 0

    def _on_training_start(self) -> None:
        self._last = self.num_timesteps

    def _on_step(self) -> bool:
        if self.num_timesteps - self._last >= self.every:
            self.episode_log.flush()
            save_checkpoint(self.model, self.run_dir, episodes=self.episode_log.episode)
            self._last = self.num_timesteps
        return True


class StepHook(BaseCallback):
    """Report progress (environment steps) to an outside progress display."""

    def __init__(self, fn) -> None:
        super().__init__()
        self.fn = fn

    def _on_step(self) -> bool:
        self.fn(self.training_env.num_envs)
        return True
