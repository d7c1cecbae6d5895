"""What a study's stages cost: wall seconds and CPU seconds, measured per stage where it runs.

A study on a small machine is bound by its CPU work, not by its longest chain: when stages share the cores, a
stage's wall time says little, but the CPU seconds of every stage add up to the work, and no schedule on ``C``
cores finishes that work in less than ``work / C``. ``jedp status`` shows both per stage.
"""

from __future__ import annotations

import os
import resource
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from typing import Any


@dataclass
class StageCost:
    """One stage's cost, in the session that finished it."""

    wall_s: float = 0.0
    """Seconds from its start to its end."""
    cpu_s: float = 0.0
    """CPU seconds (user + system) of its process, every thread, and of the child processes that ended and were
    reaped meanwhile (a training's env worker processes)."""
    cpus: int = 0
    """CPUs of the machine it ran on (``os.cpu_count()``)."""

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def cpu_seconds() -> float:
    """CPU seconds of this process so far, plus those of its reaped children."""
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + children.ru_utime + children.ru_stime


@contextmanager
def measured() -> Iterator[StageCost]:
    """Measure the block; the ``StageCost`` it yields is filled in when the block ends (also on an error)."""
    cost = StageCost(cpus=os.cpu_count() or 1)
    wall0, cpu0 = time.perf_counter(), cpu_seconds()
    try:
        yield cost
    finally:
        cost.wall_s = round(time.perf_counter() - wall0, 2)
        cost.cpu_s = round(cpu_seconds() - cpu0, 2)
