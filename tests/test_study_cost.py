"""``jedp.study.cost``: a stage's CPU seconds count its threads and its finished worker processes, not its waits."""

from __future__ import annotations

import subprocess
import sys
import threading
import time

from jedp.study.cost import measured


def _spin(seconds: float) -> None:
    end = time.process_time() + seconds
    while time.process_time() < end:
        pass


def test_cpu_time_counts_threads_and_reaped_children_but_not_sleep():
    with measured() as cost:
        worker = threading.Thread(target=_spin, args=(0.3,))
        worker.start()
        worker.join()
        child = "import time\nend = time.process_time() + 0.4\nwhile time.process_time() < end: pass"
        subprocess.run([sys.executable, "-c", child], check=True)
        time.sleep(0.5)
    assert cost.wall_s >= 0.5 + 0.3 + 0.4 - 0.05
    # Both spins (0.7 s) and the child's start-up; the sleep costs nothing.
    assert 0.65 <= cost.cpu_s < cost.wall_s - 0.3, cost
    assert cost.cpus >= 1


def test_a_failing_block_is_still_measured():
    try:
        with measured() as cost:
            _spin(0.1)
            raise KeyError("stage failed")
    except KeyError:
        pass
    assert cost.cpu_s >= 0.09 and cost.wall_s >= 0.09
