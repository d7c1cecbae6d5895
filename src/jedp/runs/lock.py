"""One writer per folder: a lock file holding the writer's pid, host, start time and command.

Every command that writes into a study or run folder (``jedp reproduce``, ``jedp train``,
``benchmarks/baselines.py``) holds ``FOLDER/.lock`` while it writes; readers (``jedp status``, a report's
re-render) never need it. A second writer is refused with the holder named; a lock whose process is gone
(same host, pid not running: a writer killed with SIGKILL, a machine that rebooted) is taken over with a
warning. A lock from another host cannot be checked from here and is never taken over.
"""

from __future__ import annotations

import json
import os
import socket
import sys
import time
from pathlib import Path
from typing import Any

LOCK_NAME = ".lock"


class FolderBusy(ValueError):
    """Another writer holds the folder's lock."""


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process: it exists
        return True
    return True


def _holder(path: Path) -> dict[str, Any] | None:
    """The lock's record; None where it is unreadable (a writer killed between creating and filling it)."""
    try:
        record = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return record if isinstance(record, dict) and isinstance(record.get("pid"), int) else None


def describe(record: dict[str, Any]) -> str:
    return (
        f"pid {record.get('pid')} on {record.get('host')} since {record.get('started')} ({record.get('command', '?')})"
    )


class FolderLock:
    """``with FolderLock(folder):`` holds ``folder/.lock``; re-entrant within one process.

    Raises ``FolderBusy`` (a ``ValueError``: the CLI's one-line error, exit 2) when a live writer holds it.
    """

    _held: dict[tuple[int, Path], int] = {}
    """(pid, lock file) this process holds, with how many times (nested sections of one writer); keyed by pid
    too, so that a forked child does not take its parent's lock for its own."""

    def __init__(self, folder: str | Path) -> None:
        self.folder = Path(folder)
        self.path = self.folder / LOCK_NAME

    def __enter__(self) -> FolderLock:
        self.acquire()
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()

    def acquire(self) -> None:
        key = (os.getpid(), self.path.resolve())
        if key in self._held:
            self._held[key] += 1
            return
        record = {
            "pid": os.getpid(),
            "host": socket.gethostname(),
            "started": time.strftime("%Y-%m-%d %H:%M:%S %Z"),
            "command": " ".join(sys.argv),
        }
        self.folder.mkdir(parents=True, exist_ok=True)
        for _ in range(3):
            try:
                fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                self._take_over_if_stale()
                continue
            with os.fdopen(fd, "w") as fh:
                fh.write(json.dumps(record))
            self._held[key] = 1
            return
        raise FolderBusy(f"{self.folder}: its lock {self.path} keeps changing hands; try again")

    def _take_over_if_stale(self) -> None:
        """Remove a stale lock (its writer gone) with a warning; raise ``FolderBusy`` for a live one."""
        holder = _holder(self.path)
        here = socket.gethostname()
        if holder is not None and (holder.get("host") != here or _alive(holder["pid"])):
            raise FolderBusy(
                f"{self.folder}: another writer holds it, {describe(holder)}; wait for it to finish or stop it "
                f"(a lock left by a dead process on this host is taken over; delete {self.path} by hand only if "
                "that writer is surely gone)"
            )
        why = "unreadable" if holder is None else f"its writer, {describe(holder)}, is gone"
        print(f"warning: {self.folder}: taking over a stale lock ({why})", file=sys.stderr)
        self.path.unlink(missing_ok=True)

    def release(self) -> None:
        key = (os.getpid(), self.path.resolve())
        count = self._held.get(key, 0)
        if count > 1:
            self._held[key] = count - 1
            return
        self._held.pop(key, None)
        holder = _holder(self.path)
        if holder is not None and holder.get("pid") == os.getpid() and holder.get("host") == socket.gethostname():
            self.path.unlink(missing_ok=True)
