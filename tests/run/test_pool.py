"""The bench's process pool ends its workers with it: on an exception in the block, and
when the parent dies without cleaning up (SIGKILL)."""

import os
import signal
import subprocess
import sys
import time

import pytest

from qpservo.run.pool import episode_pool


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # a zombie is dead for our purpose
    with open(f"/proc/{pid}/stat") as f:
        return f.read().split()[2] != "Z"


def _wait_dead(pids, timeout_s):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and any(_alive(p) for p in pids):
        time.sleep(0.1)
    return [p for p in pids if _alive(p)]


def test_an_exception_in_the_block_ends_the_running_workers():
    t0 = time.monotonic()
    with pytest.raises(KeyboardInterrupt):
        with episode_pool(2, grace_s=5.0) as pool:
            futs = [pool.submit(time.sleep, 120) for _ in range(4)]
            while not any(f.running() for f in futs):
                time.sleep(0.05)
            pids = list(pool._processes)
            raise KeyboardInterrupt
    assert pids and not _wait_dead(pids, 5.0)
    assert time.monotonic() - t0 < 60  # not the 2 x 120 s the sleeps would take
    assert not any(f.done() and not f.cancelled() and f.exception() is None for f in futs)


SCRIPT = """
import sys, time
from qpservo.run.pool import episode_pool
with episode_pool(2, parent_check_s=0.2, grace_s=2.0) as pool:
    futs = [pool.submit(time.sleep, 120) for _ in range(2)]
    while not all(f.running() for f in futs):
        time.sleep(0.05)
    print(*pool._processes, flush=True)
    time.sleep(120)
"""


def test_workers_end_when_their_parent_is_killed():
    env = {**os.environ, "PYTHONPATH": os.getcwd()}
    proc = subprocess.Popen([sys.executable, "-c", SCRIPT], stdout=subprocess.PIPE, env=env)
    try:
        pids = [int(p) for p in proc.stdout.readline().split()]
        assert len(pids) == 2 and all(_alive(p) for p in pids)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
        assert not _wait_dead(pids, 10.0)
    finally:
        proc.kill()
