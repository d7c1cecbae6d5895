"""The study's progress bar, and the fault injection the kill-and-rerun tests use."""

from __future__ import annotations

import os

#: Fault injection for the kill-and-rerun tests: the process SIGKILLs itself once the study's progress
#: passes this many env steps (counted over all sessions, as the bar counts them).
KILL_AT_STEP_ENV = "JEDP_TEST_KILL_AT_STEP"


class Progress:
    """One bar over all planned environment steps, labelled with the current stage, with ETA."""

    def __init__(self, total: int, argv: list[str]) -> None:
        from tqdm import tqdm

        self.bar = tqdm(total=total, unit="step", dynamic_ncols=True, smoothing=0.05)
        self.argv = argv
        kill_at = os.environ.get(KILL_AT_STEP_ENV)
        self._kill_at = int(kill_at) if kill_at else None

    def stage(self, name: str) -> None:
        self.bar.set_description(name[:48])

    def advance_steps(self, n: int = 1) -> None:
        self.bar.update(n)
        if self._kill_at is not None and self.bar.n >= self._kill_at:
            import signal

            self.bar.refresh()
            os.kill(os.getpid(), signal.SIGKILL)

    def close(self) -> None:
        self.bar.close()
