"""Ray for the project's batch jobs (``cone-eval sweep``, ``cone-eval paper --ray``): a
session on local Ray or a cluster (:func:`ray_session`), and functions mapped over items
as Ray tasks of one CPU each, results as they finish (:func:`map_unordered`). Ray is the
``cluster`` extra: :func:`ray_available` says whether it imports."""

from __future__ import annotations

import contextlib
import logging
import os
import socket
from collections.abc import Callable, Iterator, Sequence
from typing import Any

__all__ = ["OBJECT_STORE_MB", "map_unordered", "ray_available", "ray_info", "ray_session"]

OBJECT_STORE_MB = 200
"""Object store of a local Ray instance, in MiB. Ray's default is 30% of the RAM, reserved
for objects this workload never has: a cell's result is a few kB, a paper run's (with the
analytic defender's logs) about a MB."""


def ray_available() -> bool:
    """Whether Ray can be imported (the ``cluster`` extra)."""
    try:
        import ray  # noqa: F401
    except ImportError:
        return False
    return True


def _cpus() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def _check_reachable(address: str, timeout: float = 10.0) -> None:
    """``ConnectionError`` at once when nothing answers at a ``HOST:PORT`` or
    ``ray://HOST:PORT`` address: ``ray.init`` would retry for minutes, logging each try."""
    hostport = address.removeprefix("ray://")
    host, _, port = hostport.rpartition(":")
    if not host or not port.isdigit():  # "auto", or a form Ray resolves itself
        return
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=timeout).close()
    except OSError as e:
        raise ConnectionError(f"nothing answers at {host}:{port} ({e.strerror or e})") from None


@contextlib.contextmanager
def ray_session(address: str | None = None, *, num_cpus: int | None = None) -> Iterator[None]:
    """Ray for the block: a Ray already initialised in this process is used as it is (a
    test's, a notebook's) and left running; otherwise ``address`` (or ``$RAY_ADDRESS``) is
    joined, or a new local instance started with ``num_cpus`` (default: the CPUs this
    process may use), a small object store (:data:`OBJECT_STORE_MB`), no dashboard and only
    errors logged; what this function started, it shuts down. ``ConnectionError`` when
    the address cannot be reached."""
    import ray

    if ray.is_initialized():
        yield
        return
    address = address or os.environ.get("RAY_ADDRESS") or "local"
    kw: dict[str, Any] = {"include_dashboard": False, "logging_level": logging.ERROR}
    if address == "local":  # "local": a new instance even if `ray start` runs here
        kw.update(num_cpus=num_cpus or _cpus(), object_store_memory=OBJECT_STORE_MB * 2**20)
    else:
        _check_reachable(address)
    ray.init(address=address, **kw)
    try:
        yield
    finally:
        ray.shutdown()


def ray_info() -> dict[str, Any]:
    """The Ray cluster this process is connected to: nodes alive and CPUs."""
    import ray

    nodes = [n for n in ray.nodes() if n.get("Alive")]
    return {"nodes": len(nodes), "cpus": int(ray.cluster_resources().get("CPU", 0))}


def map_unordered(
    fn: Callable[..., Any], calls: Sequence[tuple[Any, ...]], *, use_ray: bool
) -> Iterator[tuple[int, Any, BaseException | None]]:
    """``fn(*calls[i])`` for each ``i``, yielded as ``(i, result, None)`` or
    ``(i, None, error)`` as each finishes: as Ray tasks of one CPU each (in a
    :func:`ray_session`; ``fn`` must be a module-level function, which workers import) or,
    without ``use_ray``, one after the other in this process. Closing the iterator early
    (an error, Ctrl-C) cancels the tasks not yet finished."""
    if not use_ray:
        for i, args in enumerate(calls):
            try:
                value = fn(*args)
            except Exception as e:  # reported per call, as a task's failure is
                yield i, None, e
            else:
                yield i, value, None
        return
    import ray

    task = ray.remote(num_cpus=1)(fn)
    pending = {task.remote(*args): i for i, args in enumerate(calls)}
    refs = list(pending)
    try:
        while refs:
            done, refs = ray.wait(refs, num_returns=1)
            i = pending.pop(done[0])
            try:
                value = ray.get(done[0])
            except ray.exceptions.RayError as e:
                yield i, None, e
            else:
                yield i, value, None
    finally:
        for ref in refs:
            with contextlib.suppress(Exception):
                ray.cancel(ref, force=True)
