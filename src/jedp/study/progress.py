"""The study's progress bar, and the fault injection the kill-and-rerun tests use."""

from __future__ import annotations

import os

#: Fault injection for the kill-and-rerun tests: the process SIGKILLs itself once the study's progress
#: passes this many env steps (counted over all sessions, as the bar counts them).
KILL_AT_STEP_ENV = "JEDP_TEST_KILL_AT_STEP"
KILL_SIGNAL_ENV = "JEDP_TEST_KILL_SIGNAL"
"""The signal (a name, e.g. ``SIGTERM``) that ``KILL_AT_STEP_ENV`` sends; ``SIGKILL`` when unset."""
KILL_WORKER_ENV = "JEDP_TEST_KILL_WORKER"
"""Fault injection for the dying-worker test: ``STEPS:MARKER``. The Ray worker running a stage SIGKILLs itself
(not the driver) once that stage has reported STEPS env steps, if the file MARKER does not exist yet (it is
created first, so only one worker dies)."""


def maybe_kill_worker(steps: int) -> None:
    """``KILL_WORKER_ENV``'s injection, called by a Ray worker's progress with its stage's steps so far."""
    spec = os.environ.get(KILL_WORKER_ENV)
    if not spec:
        return
    at, marker = spec.split(":", 1)
    if steps < int(at):
        return
    try:
        fd = os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
    except FileExistsError:
        return
    os.write(fd, str(os.getpid()).encode())
    os.close(fd)
    import signal

    os.kill(os.getpid(), signal.SIGKILL)


class Progress:
    """One bar over all planned environment steps, labelled with the current stage, with ETA."""

    def __init__(self, total: int, argv: list[str]) -> None:
        from tqdm import tqdm

        self.bar = tqdm(total=total, unit="step", dynamic_ncols=True, smoothing=0.05)
        self.argv = argv
        kill_at = os.environ.get(KILL_AT_STEP_ENV)
        self._kill_at = int(kill_at) if kill_at else None
        self._kill_signal = os.environ.get(KILL_SIGNAL_ENV) or "SIGKILL"

    def stage(self, name: str) -> None:
        self.bar.set_description(name[:48])

    def advance_steps(self, n: int = 1) -> None:
        self.bar.update(n)
        if self._kill_at is not None and self.bar.n >= self._kill_at:
            import signal

            self.bar.refresh()
            self._kill_at = None  # once: a signal the process survives (SIGTERM) must not repeat
            os.kill(os.getpid(), signal.Signals[self._kill_signal])

    def close(self) -> None:
        self.bar.close()
