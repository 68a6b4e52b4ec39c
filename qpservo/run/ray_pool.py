"""Bench episodes as Ray tasks: ``qpservo bench ... --executor ray [--address auto|HOST:PORT]``.

:func:`ray_episode_pool` is the counterpart of :func:`qpservo.run.pool.episode_pool`: a
``with`` block whose ``submit(fn, *args)`` returns a ``concurrent.futures.Future``, so the
bench streams results as they finish exactly as with the process pool. Episodes are
independent and seeded, so a Ray bench gives the same numbers per episode as the pool.

* Each episode is one task (``num_cpus=1``): ``max_retries=1`` makes Ray run it again once
  when its worker dies (a killed process, a lost node); application errors are not
  retried (an episode reports its own crash). A task lost twice raises from its future,
  and the bench reports the episode as ``lost`` (:func:`outcome`) instead of dropping it.
* ``address=None`` starts a local Ray with ``num_cpus`` CPUs (and stops it with the block);
  ``"auto"`` or ``"HOST:PORT"`` joins a running cluster (``ray start --head``,
  docs/cluster.md) and leaves it running.
* Any exception leaving the block (Ctrl-C; SIGTERM as ``Terminated``) cancels every task
  not finished (``ray.cancel(force=True)`` ends their workers).

``ray`` is imported only here, when asked for (``pip install 'qpservo[cluster]'``).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from concurrent.futures import Future
from contextlib import contextmanager
from typing import Any

from qpservo.errors import QPServoError


class ClusterUnavailable(QPServoError, RuntimeError):
    """Ray is not installed, or the cluster at the given address cannot be reached."""


def require_ray() -> Any:
    try:
        import ray
    except ImportError:
        raise ClusterUnavailable(
            "--executor ray needs the ray package: pip install 'qpservo[cluster]'"
        ) from None
    return ray


class RayPool:
    """``submit(fn, *args) -> Future`` over Ray tasks (see the module docstring)."""

    def __init__(self, ray: Any, *, max_retries: int = 1) -> None:
        self.ray, self.max_retries = ray, int(max_retries)
        self.refs: list[Any] = []
        self._remote: dict[Callable[..., Any], Any] = {}

    def submit(self, fn: Callable[..., Any], *args: Any) -> Future:
        remote = self._remote.get(fn)
        if remote is None:
            remote = self._remote[fn] = self.ray.remote(fn).options(
                num_cpus=1, max_retries=self.max_retries, retry_exceptions=False
            )
        ref = remote.remote(*args)
        self.refs.append(ref)
        return ref.future()

    def cancel_all(self) -> None:
        ready, pending = self.ray.wait(self.refs, num_returns=len(self.refs), timeout=0)
        for ref in pending:
            self.ray.cancel(ref, force=True)


@contextmanager
def ray_episode_pool(
    *, address: str | None = None, num_cpus: int | None = None, max_retries: int = 1
) -> Iterator[RayPool]:
    """A :class:`RayPool` on a local Ray (``address=None``) or a running cluster."""
    ray = require_ray()
    started = not ray.is_initialized()
    if started:
        try:
            ray.init(
                address=address,
                num_cpus=num_cpus if address is None else None,
                include_dashboard=False,
                log_to_driver=False,
            )
        except ConnectionError as exc:
            raise ClusterUnavailable(f"no Ray cluster at {address!r}: {exc}") from None
    pool = RayPool(ray, max_retries=max_retries)
    try:
        yield pool
    except BaseException:
        pool.cancel_all()
        raise
    finally:
        if started:
            ray.shutdown()


def outcome(fut: Future) -> dict:
    """An episode's report from its future; a task whose worker was lost twice (or a
    broken pool) becomes a report with status ``lost`` and the reason, never a gap."""
    try:
        return fut.result()
    except Exception as exc:
        return {
            "success": False,
            "status": "lost",
            "stop_reason": f"the episode's worker was lost ({type(exc).__name__}: "
            f"{' '.join(str(exc).split())[:300]})",
        }
