"""A process pool for bench episodes whose workers end with it.

``ProcessPoolExecutor`` alone leaves its workers running their episodes when the bench
is stopped: a SIGTERM or Ctrl-C to the bench (or a crash of its main process) ends the
parent, and the orphaned workers keep the cores busy for their whole episodes. Here:

* any exception leaving the ``with`` block (``KeyboardInterrupt``; ``Terminated`` under
  :func:`~qpservo.run.safety.terminate_on_signals`) cancels the episodes not started and
  sends each running worker SIGTERM -- its episode ends through its own exit path (the
  arm stopped, ``report.json`` written with status ``terminated``) -- then kills what is
  left after ``grace_s``;
* each worker watches its parent and, when the parent is gone (killed with SIGKILL, it
  could not clean up), sends itself SIGTERM and exits after ``grace_s`` at the latest.

Workers are spawned (never forked: MuJoCo's EGL contexts do not survive a fork).
"""

from __future__ import annotations

import os
import signal
import threading
import time
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager
from multiprocessing import get_context

from qpservo.run.safety import Terminated


def _watch_parent(parent_pid: int, every_s: float, grace_s: float) -> None:
    """Worker initializer: a daemon thread that terminates this worker when its parent is
    gone (re-parented), and SIGTERM raising :class:`Terminated` so an episode ends cleanly."""

    def handler(signum, frame):  # pragma: no cover - runs in the worker
        raise Terminated(signum)

    signal.signal(signal.SIGTERM, handler)

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(every_s)
        os.kill(os.getpid(), signal.SIGTERM)  # the episode ends through its exit path
        # ... but the worker's own loop would then wait for its next job forever (it holds
        # both ends of the call queue): leave after a grace period whatever happens
        time.sleep(grace_s)
        os._exit(128 + signal.SIGTERM)

    threading.Thread(target=watch, name="parent-watch", daemon=True).start()


@contextmanager
def episode_pool(
    workers: int, *, grace_s: float = 10.0, parent_check_s: float = 1.0
) -> Iterator[ProcessPoolExecutor]:
    """A spawn ``ProcessPoolExecutor`` with ``max(1, workers)`` workers, stopped with the
    block (see the module doc)."""
    pool = ProcessPoolExecutor(
        max_workers=max(1, int(workers)),
        mp_context=get_context("spawn"),
        initializer=_watch_parent,
        initargs=(os.getpid(), parent_check_s, grace_s),
    )
    try:
        yield pool
    except BaseException:
        stop_workers(pool, grace_s=grace_s)
        raise
    pool.shutdown(wait=True)


def stop_workers(pool: ProcessPoolExecutor, *, grace_s: float) -> None:
    """Cancel what has not started, SIGTERM the running workers, kill them after
    ``grace_s`` [s]."""
    procs = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        if p.is_alive():
            p.terminate()
    deadline = time.monotonic() + grace_s
    for p in procs:
        p.join(timeout=max(0.0, deadline - time.monotonic()))
        if p.is_alive():
            p.kill()
            p.join(timeout=1.0)
