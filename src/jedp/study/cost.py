"""What a study's stages cost: wall seconds and CPU seconds, measured per stage where it runs.

A study on a small machine is bound by its CPU work, not by its longest chain: when stages share the cores, a
stage's wall time says little, but the CPU seconds of every stage add up to the work, and no schedule on ``C``
cores finishes that work in less than ``work / C``. ``jedp status`` shows both per stage.
"""

from __future__ import annotations

import os
import resource
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any


@dataclass
class StageCost:
    """One stage's cost, in the session that finished it."""

    wall_s: float = 0.0
    """Seconds from its start to its end."""
    cpu_s: float = 0.0
    """CPU seconds (user + system) of its process (every thread) and of the processes it started: those that ended
    and were reaped, and on Linux also those below a child that still runs (a training's env workers under
    multiprocessing's fork server), sampled once a second."""
    cpus: int = 0
    """CPUs of the machine it ran on (``os.cpu_count()``)."""

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def cpu_seconds() -> float:
    """CPU seconds of this process so far, plus those of its reaped children."""
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + children.ru_utime + children.ru_stime


class GrandchildSampler:
    """CPU seconds of the processes below this process's children, read from ``/proc`` once a ``period_s``.

    ``RUSAGE_CHILDREN`` counts a child once it is reaped, with whatever it reaped in turn. A process started
    through a child that outlives the block (SB3's env workers are the fork server's children) is counted by
    no rusage: this samples each such process's CPU while it runs and keeps the last reading. Only processes
    whose child of ours still runs at the end count (below a reaped child, rusage already has them), less
    what they had used when first seen if they were already running at the start. A process that ends
    between two samples loses at most ``period_s`` of CPU. Off (0 s) where there is no ``/proc``.
    """

    def __init__(self, period_s: float = 1.0) -> None:
        self.period_s = period_s
        self._pid = os.getpid()
        self._tick = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100
        self._first: dict[int, float] = {}
        self._last: dict[int, tuple[int, float]] = {}  # pid -> (our child above it, CPU seconds)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.enabled = Path("/proc/self/stat").exists()

    def _processes(self) -> dict[int, tuple[int, float]]:
        """pid -> (parent pid, CPU seconds) of every process readable in /proc."""
        procs = {}
        for entry in os.scandir("/proc"):
            if not entry.name.isdigit():
                continue
            try:
                with open(f"/proc/{entry.name}/stat", "rb") as f:
                    fields = f.read().rsplit(b")", 1)[1].split()  # after "pid (comm)": the name may hold spaces
            except OSError:  # ended meanwhile
                continue
            procs[int(entry.name)] = (int(fields[1]), (int(fields[11]) + int(fields[12])) / self._tick)
        return procs

    def sample(self) -> set[int]:
        """Read every process below a child of ours; return our children now running."""
        procs = self._processes()
        children = {pid for pid, (ppid, _) in procs.items() if ppid == self._pid}
        for pid, (ppid, cpu) in procs.items():
            ancestor, seen = ppid, 0
            while ancestor in procs and ancestor not in children and seen < 64:
                ancestor, seen = procs[ancestor][0], seen + 1
            if ancestor in children and ppid != self._pid:
                # The first sample (before the thread starts) sets the baseline of what already runs.
                self._first.setdefault(pid, cpu if self._thread is None else 0.0)
                self._last[pid] = (ancestor, cpu)
        return children

    def start(self) -> GrandchildSampler:
        if self.enabled:
            self.sample()
            self._thread = threading.Thread(target=self._loop, name="jedp-cpu-sampler", daemon=True)
            self._thread.start()
        return self

    def _loop(self) -> None:
        while not self._stop.wait(self.period_s):
            self.sample()

    def stop(self) -> float:
        """Stop sampling; the CPU seconds counted (0 when off)."""
        if self._thread is None:
            return 0.0
        self._stop.set()
        self._thread.join()
        running = self.sample()
        return sum(cpu - self._first[pid] for pid, (child, cpu) in self._last.items() if child in running)


@contextmanager
def measured() -> Iterator[StageCost]:
    """Measure the block; the ``StageCost`` it yields is filled in when the block ends (also on an error)."""
    cost = StageCost(cpus=os.cpu_count() or 1)
    wall0, cpu0 = time.perf_counter(), cpu_seconds()
    sampler = GrandchildSampler().start()
    try:
        yield cost
    finally:
        below = sampler.stop()
        cost.wall_s = round(time.perf_counter() - wall0, 2)
        cost.cpu_s = round(cpu_seconds() - cpu0 + below, 2)
