"""Training callbacks: the episode curve on disk, atomic exact-resume checkpoints, and stop requests."""

from __future__ import annotations

import csv
import json
import os
import shutil
import signal
import sys
import threading
import time
from pathlib import Path

from stable_baselines3.common.callbacks import BaseCallback

from jedp.runs.folder import EPISODE_FIELDS, write_atomic
from jedp.train import resume_state

__all__ = ["Checkpoint", "EpisodeLog", "StepHook", "StopRequest", "save_checkpoint"]


class EpisodeLog(BaseCallback):
    """Append one CSV row per finished episode (from SB3's Monitor ``info["episode"]``).

    ``wall_offset_s`` is the training wall time of earlier sessions, so that ``wall_s`` keeps counting
    across resumes.
    """

    def __init__(self, path: Path, start_episode: int = 0, wall_offset_s: float = 0.0) -> None:
        super().__init__()
        self.path = Path(path)
        self.episode = start_episode
        self.wall_offset_s = float(wall_offset_s)
        self._fh = None
        self._writer = None
        self._t0 = time.time()

    def wall_s(self) -> float:
        """Training wall time so far, this session and the earlier ones."""
        return self.wall_offset_s + time.time() - self._t0

    def _on_training_start(self) -> None:
        # A file a killed session created but never wrote into has no header either.
        new = not self.path.exists() or self.path.stat().st_size == 0
        self._fh = self.path.open("a", newline="")
        self._writer = csv.DictWriter(self._fh, fieldnames=EPISODE_FIELDS)
        if new:
            self._writer.writeheader()
            self.flush()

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
                    "wall_s": round(self.wall_s(), 2),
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


def save_checkpoint(model, run_dir: Path, *, episodes: int, wall_s: float, keep: int = 2) -> Path:
    """Write model, normalization statistics and the exact-resume state atomically.

    Everything is written into a temporary folder that is renamed into place, and the pointer file
    ``checkpoints/latest.json`` is replaced atomically, so a kill at any instant leaves the previous
    checkpoint intact. Call it between rollouts (after PPO's update): see ``jedp.train.resume_state``.
    """
    ck_root = run_dir / "checkpoints"
    ck_root.mkdir(parents=True, exist_ok=True)
    step = int(model.num_timesteps)
    final = ck_root / f"ckpt_{step:010d}"
    tmp = ck_root / f".tmp_{step:010d}_{os.getpid()}"
    meta = {"num_timesteps": step, "episodes": episodes, "wall_s": round(wall_s, 2), "exact": True}
    try:
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir()
        model.save(tmp / "model.zip")
        venv = model.get_vec_normalize_env()
        if venv is not None:
            venv.save(str(tmp / "vecnormalize.pkl"))
        resume_state.save(model, tmp / resume_state.RESUME_FILE)
        write_atomic(tmp / "state.json", json.dumps(meta))
        if final.exists():  # the same step checkpointed again (a final checkpoint right after a periodic one)
            shutil.rmtree(final)
        os.replace(tmp, final)
    except OSError as exc:
        # A full disk or a read-only folder: the half-written checkpoint goes, the previous one stays current.
        shutil.rmtree(tmp, ignore_errors=True)
        raise OSError(
            exc.errno,
            f"{run_dir}: checkpoint at step {step} not written ({exc.strerror or exc}); "
            "the previous checkpoint is kept",
        ) from None
    write_atomic(ck_root / "latest.json", json.dumps({"checkpoint": final.name, **meta}))
    for old in sorted(ck_root.glob("ckpt_*"))[:-keep]:
        shutil.rmtree(old, ignore_errors=True)
    return final


class StopRequest:
    """SIGINT/SIGTERM turned into a request to stop at the next checkpoint (installed while training).

    The first signal lets the current rollout and update finish, checkpoints, and stops: nothing is lost
    and the resume is exact. A second signal stops at once (``KeyboardInterrupt``); the last checkpoint
    is kept.
    """

    def __init__(self) -> None:
        self.signum: int | None = None
        self._previous: dict[int, object] = {}

    def _handle(self, signum, frame) -> None:
        if self.signum is not None:
            raise KeyboardInterrupt
        self.signum = signum
        print(
            f"\n{signal.Signals(signum).name}: finishing this rollout to save a checkpoint, then stopping "
            "(send it again to stop at once and keep the last checkpoint)",
            file=sys.stderr,
            flush=True,
        )

    def __enter__(self) -> StopRequest:
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous.clear()


class Checkpoint(BaseCallback):
    """Checkpoint between rollouts every ``every`` env steps or ``every_s`` seconds, and when asked to stop.

    Rollout start is the one point where PPO has applied its update and not yet stepped the envs again,
    so a checkpoint there loses no update and resumes exactly.
    """

    def __init__(
        self, run_dir: Path, every: int, every_s: float, episode_log: EpisodeLog, stop: StopRequest | None = None
    ) -> None:
        super().__init__()
        self.run_dir = Path(run_dir)
        self.every = max(1, int(every))
        self.every_s = float(every_s)
        self.episode_log = episode_log
        self.stop = stop
        self.stopped = False
        self._last = 0
        self._last_t = 0.0

    def _on_training_start(self) -> None:
        self._last = self.num_timesteps
        self._last_t = time.monotonic()

    @property
    def last_step(self) -> int:
        """Env steps of the newest checkpoint (or of this session's start, before its first one)."""
        return int(self._last)

    def _stop_requested(self) -> bool:
        return self.stop is not None and self.stop.signum is not None

    def _on_rollout_start(self) -> None:
        fresh = self.num_timesteps > self._last
        due = (
            self.num_timesteps - self._last >= self.every
            or time.monotonic() - self._last_t >= self.every_s
            or self._stop_requested()
        )
        if fresh and due:
            self.episode_log.flush()
            save_checkpoint(
                self.model, self.run_dir, episodes=self.episode_log.episode, wall_s=self.episode_log.wall_s()
            )
            self._last, self._last_t = self.num_timesteps, time.monotonic()
        self.stopped = self._stop_requested()

    def _on_step(self) -> bool:
        # False ends learn() before this rollout's first step counts: the checkpoint just taken is current.
        return not self.stopped


class StepHook(BaseCallback):
    """Report progress (environment steps) to an outside progress display."""

    def __init__(self, fn) -> None:
        super().__init__()
        self.fn = fn

    def _on_step(self) -> bool:
        self.fn(self.training_env.num_envs)
        return True
