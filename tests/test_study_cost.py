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


GRANDCHILD = """
import multiprocessing as mp, sys, time

def spin():
    end = time.process_time() + 2.5
    while time.process_time() < end:
        pass

if __name__ == "__main__":
    # A fork server outlives its children, as SB3's SubprocVecEnv workers' does: no rusage counts them.
    mp.set_start_method("forkserver")
    sys.stdin.readline()  # the test measures from here
    p = mp.Process(target=spin)
    p.start()
    p.join()
    print("joined", flush=True)
    sys.stdin.read()  # stay alive (and keep the fork server) until the test has measured
"""


def test_workers_under_a_fork_server_are_counted_while_their_parent_runs(tmp_path):
    script = tmp_path / "fork_server_worker.py"  # a file: the fork server imports the worker's function from it
    script.write_text(GRANDCHILD)
    proc = subprocess.Popen([sys.executable, str(script)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        with measured() as cost:
            proc.stdin.write("go\n")
            proc.stdin.flush()
            assert proc.stdout.readline().strip() == "joined"
            time.sleep(1.2)  # a sample after the worker ended keeps its last reading
    finally:
        proc.communicate("", timeout=60)
    # The worker's 2.5 s under the fork server, which still runs, less at most a sampling period (1 s) lost at its
    # end; the child itself is not counted (it runs, nobody reaped it).
    assert 1.4 <= cost.cpu_s <= 3.0, cost
